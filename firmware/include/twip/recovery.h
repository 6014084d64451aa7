/**
 * @file recovery.h
 * @brief Push recovery: detect a large disturbance of the balance in TRACK,
 *        give the balance priority over the tracking while it lasts, then
 *        rejoin the path at its nearest point (docs/firmware.md, "Push
 *        recovery").
 *
 * A shove sets the body pitching at several rad/s. The tracking controller
 * meanwhile keeps asking for the reference's speed (its position loop pulls
 * the vehicle back towards a reference the push has left behind, the other
 * way to the fall), keeps the per-wheel torque at CTRL_TAU_MAX (below what the
 * drive can give at low speed) and, once the body is caught, has a reference
 * far off that it drives back to at the speed loop's pace. The phases, per tick
 * in TRACK (twip_recovery_update, from the tilt estimate):
 *
 *   NORMAL  -> CATCH   when |theta| > RCV_TILT or |theta_rate| > RCV_RATE
 *                      (and RCV_ENABLE is 1);
 *   CATCH              balance only: the speed part of the s2 surface (the
 *                      position and speed loop) is off and its integral held,
 *                      the command prefilters follow the measured speed and
 *                      yaw rate (the controller's hold step), and each wheel's
 *                      torque may use the drive's range up to RCV_TAU_MAX
 *                      instead of CTRL_TAU_MAX;
 *   CATCH   -> REJOIN  once |theta| < RCV_TILT_OFF and |theta_rate| <
 *                      RCV_RATE_OFF (upright and no longer pitching), or after
 *                      RCV_CATCH_MAX s;
 *   REJOIN             the tracking controller again (its speed integral
 *                      cleared), with the trajectory clock moved each tick to
 *                      the path's point nearest the vehicle along the path
 *                      (the along-path error over the reference speed: one
 *                      Newton step of the projection per tick, at most
 *                      TWIP_RCV_SHIFT_MAX_S), so the vehicle regains the
 *                      reference's speed where it is instead of running back
 *                      to where the push left the reference. One recovery's
 *                      shift stays within twice the time since it began (the
 *                      vehicle cannot have moved along the path further than
 *                      that relative to a reference at speed v_r: a bound
 *                      for the projection, which on a closed path seen from
 *                      inside it can walk round the path), and the caller
 *                      keeps the trajectory time at or after the path's start
 *                      (twip_recovery_floor_shift);
 *   REJOIN  -> NORMAL  once |v - v_r| < TWIP_RCV_V_TOL_MPS, or after RCV_REJOIN_MAX s;
 *   a new disturbance in REJOIN goes back to CATCH.
 *
 * The trajectory time therefore lags (or leads) the clock by the accumulated
 * shift (twip_recovery_clock_shift_s): the schedule slips by what the push
 * cost. Leaving TRACK (another mode, disarm, tip-over) resets to NORMAL with
 * no shift (twip_recovery_reset; a new TRACK starts its clock at 0).
 */
#ifndef TWIP_RECOVERY_H
#define TWIP_RECOVERY_H
#include "twip/common.h"

/** The largest clock shift of one REJOIN tick [s] (one Newton step). */
#define TWIP_RCV_SHIFT_MAX_S 0.25f
/** REJOIN ends once |v - v_r| is below this [m/s]. */
#define TWIP_RCV_V_TOL_MPS 0.1f

/** Phases. */
typedef enum {
  TWIP_RCV_NORMAL = 0, /**< tracking as usual */
  TWIP_RCV_CATCH = 1,  /**< balance only, the drive's full torque */
  TWIP_RCV_REJOIN = 2  /**< tracking from the path's nearest point */
} twip_rcv_phase_t;

/** Configuration (parameters RCV_*). Kept to 32 B: a twip_cfg_t is copied on
 *  the stack by twip_param_default, whose frame is at its 1,024 B budget
 *  (docs/target.md); the tick comes to twip_recovery_init separately. */
typedef struct {
  float tilt_on_rad;     /**< RCV_TILT: |theta| that starts a recovery */
  float rate_on_radps;   /**< RCV_RATE: |theta_rate| that starts a recovery */
  float tilt_off_rad;    /**< RCV_TILT_OFF: CATCH ends below this |theta| ... */
  float rate_off_radps;  /**< RCV_RATE_OFF: ... and below this |theta_rate| */
  float catch_max_s;     /**< RCV_CATCH_MAX: CATCH lasts at most this long */
  float tau_max_nm;      /**< RCV_TAU_MAX: per-wheel torque cap in CATCH */
  float rejoin_max_s;    /**< RCV_REJOIN_MAX: REJOIN lasts at most this long */
  uint8_t enable;        /**< RCV_ENABLE: 1 on, 0 off (the default: the paper's controller) */
  uint8_t speed_loop;    /**< RCV_SPEED: CATCH keeps the speed loop on the reference's speed (1) or balances only (0) */
} twip_recovery_cfg_t;

extern const twip_recovery_cfg_t twip_recovery_cfg_default;

/** State (caller-owned). */
typedef struct {
  twip_recovery_cfg_t cfg;
  uint32_t catch_max_ticks;  /**< RCV_CATCH_MAX in ticks */
  uint32_t rejoin_max_ticks; /**< RCV_REJOIN_MAX in ticks */
  uint8_t phase;          /**< twip_rcv_phase_t */
  uint32_t phase_ticks;   /**< ticks in the current phase */
  float shift_s;          /**< trajectory time = clock time + shift_s */
  uint32_t n_events;      /**< recoveries started (NORMAL or REJOIN -> CATCH) */
  uint32_t n_timeouts;    /**< CATCH or REJOIN phases ended by their time limit */
  uint32_t n_catch_ticks; /**< ticks spent in CATCH */
  float dt_s;             /**< the tick */
  float ev_shift0_s;      /**< shift_s when the current recovery began (NORMAL -> CATCH) */
  uint32_t ev_ticks;      /**< ticks since then (CATCH and REJOIN) */
} twip_recovery_t;

/** Validate cfg and the tick dt_s (TWIP_ERR_RANGE) and reset. */
twip_status_t twip_recovery_init(twip_recovery_t *ctx, const twip_recovery_cfg_t *cfg,
                                 float dt_s);

/** Back to NORMAL with no clock shift (the counters stay). */
void twip_recovery_reset(twip_recovery_t *ctx);

/** One TRACK tick's detection and phase change from the tilt estimate and the
 *  speed error v - v_r; returns the phase for this tick. Non-finite inputs
 *  count as a disturbance (CATCH) only while enabled. */
uint8_t twip_recovery_update(twip_recovery_t *ctx, float theta_rad, float theta_rate_radps,
                             float v_err_mps);

/** REJOIN: move the trajectory clock by the vehicle's position along the path
 *  from the reference point (dx, dy = vehicle - reference, m; the reference's
 *  heading delta_r and speed v_r): shift += clamp(along / v_r) when |v_r| >=
 *  0.05 m/s. Returns the shift applied this tick [s] (0 outside REJOIN). */
float twip_recovery_rejoin(twip_recovery_t *ctx, float dx_m, float dy_m, float delta_r_rad,
                           float v_r_mps);

/** Keep the trajectory time at or after the path's start: shift_s >= min_shift_s
 *  (the caller passes minus its clock time). Returns the shift. */
float twip_recovery_floor_shift(twip_recovery_t *ctx, float min_shift_s);

/** The accumulated trajectory clock shift [s]. */
float twip_recovery_clock_shift_s(const twip_recovery_t *ctx);

#endif
