/**
 * @file tick.c
 * @brief The tick policy of tick.h: the firmware's own clock from the
 *        board's wrapping tick counter.
 */
#include "twip/tick.h"
#include "common_priv.h"

#include <stddef.h>

int32_t twip_tick_diff(uint32_t a, uint32_t b)
{
  return tick_diff(a, b);
}

bool twip_tick_newer(uint32_t a, uint32_t b)
{
  return tick_diff(a, b) > 0;
}

twip_status_t twip_tick_cfg_check(const twip_tick_cfg_t *cfg)
{
  if (cfg == NULL) {
    return TWIP_ERR_NULL;
  }
  if (cfg->gap_max < 1u || cfg->gap_max > TWIP_TICK_GAP_MAX || cfg->stall_max < 1u ||
      cfg->stall_max > 100000u || cfg->ok_ticks < 1u || cfg->ok_ticks > 100000u) {
    return TWIP_ERR_RANGE;
  }
  return TWIP_OK;
}

twip_status_t twip_tick_init(twip_tick_t *t, const twip_tick_cfg_t *cfg)
{
  if (t == NULL || cfg == NULL) {
    return TWIP_ERR_NULL;
  }
  const twip_status_t st = twip_tick_cfg_check(cfg);
  if (st != TWIP_OK) {
    return st;
  }
  const twip_tick_t zero = {0};
  *t = zero;
  t->cfg = *cfg;
  t->elapsed = 1u;
  return TWIP_OK;
}

twip_status_t twip_tick_set_cfg(twip_tick_t *t, const twip_tick_cfg_t *cfg)
{
  if (t == NULL || cfg == NULL) {
    return TWIP_ERR_NULL;
  }
  const twip_status_t st = twip_tick_cfg_check(cfg);
  if (st == TWIP_OK) {
    t->cfg = *cfg;
  }
  return st;
}

static uint8_t raise(twip_tick_t *t, uint8_t ev)
{
  t->fault = ev;
  t->last_event = ev;
  t->fault_tick = t->now;
  t->ok_run = 0u;
  return ev;
}

uint8_t twip_tick_advance(twip_tick_t *t, uint32_t board_tick)
{
  if (t == NULL) {
    return TWIP_TICK_EV_NONE;
  }
  t->elapsed = 1u;
  if (board_tick - t->board == 1u && t->stall_run == 0u && t->have) {
    /* the normal tick (the common case, first) */
    t->board = board_tick;
    t->now++;
    if (t->ok_run < UINT32_MAX) {
      t->ok_run++;
    }
    if (t->fault != (uint8_t)TWIP_TICK_EV_NONE && t->ok_run >= t->cfg.ok_ticks) {
      t->fault = TWIP_TICK_EV_NONE; /* the counter is healthy again */
    }
    return TWIP_TICK_EV_NONE;
  }
  if (!t->have) {
    t->have = true;
    t->board = board_tick;
    t->now = board_tick; /* the clock starts where the board's counter is */
    return TWIP_TICK_EV_NONE;
  }
  uint8_t ev = TWIP_TICK_EV_NONE;
  bool good = false;
  const int32_t d = tick_diff(board_tick, t->board);
  if (d == 0) {
    /* a repeated tick: one call is one period; a fault once the stall lasts */
    t->n_repeated++;
    if (t->stall_run < UINT32_MAX) {
      t->stall_run++;
    }
    t->ok_run = 0u;
    if (t->stall_run == t->cfg.stall_max + 1u) {
      t->n_stalls++;
      ev = raise(t, TWIP_TICK_EV_STALL);
    }
  } else if (d < 0) {
    t->n_back++;
    t->last_jump = d;
    t->board = board_tick;
    t->stall_run = 0u;
    ev = raise(t, TWIP_TICK_EV_BACK);
  } else {
    /* the calls counted while the board stood are part of d */
    const uint32_t credit = t->stall_run;
    const uint32_t ud = (uint32_t)d;
    if (ud > credit) {
      const uint32_t e = ud - credit;
      if (e <= t->cfg.gap_max) {
        t->elapsed = e;
        t->n_missed += e - 1u;
        good = (credit == 0u);
      } else {
        t->n_jumps++;
        t->last_jump = d;
        ev = raise(t, TWIP_TICK_EV_JUMP);
      }
    } /* else: the counter halted during the stall and resumed; one period */
    t->board = board_tick;
    t->stall_run = 0u;
  }
  t->now += t->elapsed;
  if (good) {
    if (t->ok_run < UINT32_MAX) {
      t->ok_run++;
    }
    if (t->fault != (uint8_t)TWIP_TICK_EV_NONE && t->ok_run >= t->cfg.ok_ticks) {
      t->fault = TWIP_TICK_EV_NONE; /* the counter is healthy again */
    }
  } else if (ev == TWIP_TICK_EV_NONE && d != 0) {
    t->ok_run = 0u; /* the end of a stall: count the good ticks from here */
  }
  return ev;
}

bool twip_tick_fault(const twip_tick_t *t)
{
  return (t != NULL) && t->fault != (uint8_t)TWIP_TICK_EV_NONE;
}
