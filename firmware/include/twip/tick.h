/**
 * @file tick.h
 * @brief Time you can trust: wrap-safe tick arithmetic and the policy for a
 *        board tick counter that repeats, goes back, stalls or jumps
 *        (docs/firmware.md, "Time: the tick policy").
 *
 * The board gives twip_step() a 32-bit tick number, +1 per call at
 * SYS_RATE_HZ. It wraps (2^32 ticks: 248.5 days at 200 Hz, 49.7 days at
 * 1 kHz), so "later" is the signed difference: a is newer than b when
 * (int32_t)(a - b) > 0 (twip_tick_diff, twip_tick_newer), never a < b.
 *
 * The firmware keeps its own clock (twip_tick_t.now), which every time-based
 * part of it uses (trajectory clock, GCS heartbeat age, UWB range age,
 * joystick age, telemetry, signing timestamp). Per call, from the board's
 * tick b and the last one b0 (d = b - b0, signed):
 * - d = 1: the normal tick; the clock advances by 1.
 * - 1 < d <= SAFE_TICK_GAP (plus the calls already counted during a stall):
 *   missed ticks; the clock advances by d and the filters (attitude,
 *   odometry, estimator) integrate the real elapsed time d / SYS_RATE_HZ.
 * - d = 0: a repeated tick (the counter stalls); one call is one period, the
 *   clock advances by 1. After more than SAFE_TICK_STALL of calls without
 *   an advance: a STALL fault (once per stall).
 * - d < 0 (set back) or d beyond the gap: a discontinuity; the clock advances
 *   by 1, the board's counter is taken as the new reference, and it is a
 *   JUMP (forward) or BACK fault.
 * A fault is reported to the supervisor (TWIP_SUP_EV_TICK_FAULT: TRACK and
 * MANUAL stop in place along the brake ramp in BALANCE, still balancing;
 * never zero torque while armed) and stays active (TWIP_FLAG_TICK_FAULT,
 * motion modes and arming refused with TWIP_REASON_TICK_FAULT) until the
 * counter has advanced by exactly 1 per call for TWIP_TICK_OK_S.
 */
#ifndef TWIP_TICK_H
#define TWIP_TICK_H

#include "twip/common.h"

/** The signed difference a - b of two wrapping tick numbers (> 0: a is later). */
int32_t twip_tick_diff(uint32_t a, uint32_t b);
/** a is later than b, across the 2^32 wrap ((int32_t)(a - b) > 0). */
bool twip_tick_newer(uint32_t a, uint32_t b);

/** Seconds of good ticks that clear a tick fault. */
#define TWIP_TICK_OK_S 1.0f
/** Largest SAFE_TICK_GAP (ticks the filters integrate at once). */
#define TWIP_TICK_GAP_MAX 50u

/** What one call found (twip_tick_advance's event). */
typedef enum {
  TWIP_TICK_EV_NONE = 0,  /**< nothing to report */
  TWIP_TICK_EV_STALL = 1, /**< the counter has not advanced for more than SAFE_TICK_STALL */
  TWIP_TICK_EV_JUMP = 2,  /**< the counter jumped forward beyond SAFE_TICK_GAP */
  TWIP_TICK_EV_BACK = 3   /**< the counter went back */
} twip_tick_event_t;

/** Configuration (derived by twip.c from SAFE_TICK_GAP, SAFE_TICK_STALL, SYS_RATE_HZ). */
typedef struct {
  uint32_t gap_max;   /**< SAFE_TICK_GAP: most ticks one call may advance (1..TWIP_TICK_GAP_MAX) */
  uint32_t stall_max; /**< ceil(SAFE_TICK_STALL x rate): calls without an advance tolerated */
  uint32_t ok_ticks;  /**< ceil(TWIP_TICK_OK_S x rate): good calls that clear a fault */
} twip_tick_cfg_t;

/** The firmware's clock and the board counter's health; caller-owned. */
typedef struct {
  twip_tick_cfg_t cfg;
  bool have;            /**< a first tick was seen */
  uint32_t board;       /**< the board's last tick number */
  uint32_t now;         /**< the firmware's clock (ticks; wraps like the board's) */
  uint32_t elapsed;     /**< ticks this call advanced the clock (1..gap_max) */
  uint32_t stall_run;   /**< consecutive calls the board's counter did not advance */
  uint32_t ok_run;      /**< good calls since the last anomaly */
  uint8_t fault;        /**< twip_tick_event_t of the active fault (NONE: none) */
  uint8_t last_event;   /**< the last fault event */
  uint32_t fault_tick;  /**< the clock when the last fault was raised */
  int32_t last_jump;    /**< the last discontinuity (board ticks, signed) */
  uint32_t n_missed;    /**< ticks missed and integrated (the sum of d - 1 over gaps) */
  uint32_t n_repeated;  /**< calls with a repeated tick */
  uint32_t n_stalls;    /**< STALL faults */
  uint32_t n_jumps;     /**< JUMP faults */
  uint32_t n_back;      /**< BACK faults */
} twip_tick_t;

/** Validate a configuration (TWIP_ERR_NULL / RANGE). */
twip_status_t twip_tick_cfg_check(const twip_tick_cfg_t *cfg);
/** Initialise: no tick seen, no fault. */
twip_status_t twip_tick_init(twip_tick_t *t, const twip_tick_cfg_t *cfg);
/** Replace the configuration keeping the clock. */
twip_status_t twip_tick_set_cfg(twip_tick_t *t, const twip_tick_cfg_t *cfg);
/**
 * One call with the board's tick number: advances t->now by t->elapsed (the
 * policy above) and returns the fault event this call raised (a STALL once
 * per stall, a JUMP or BACK per discontinuity; TWIP_TICK_EV_NONE otherwise).
 * NULL t: TWIP_TICK_EV_NONE.
 */
uint8_t twip_tick_advance(twip_tick_t *t, uint32_t board_tick);
/** A tick fault is active (raised and not yet cleared by TWIP_TICK_OK_S of good ticks). */
bool twip_tick_fault(const twip_tick_t *t);

#endif /* TWIP_TICK_H */
