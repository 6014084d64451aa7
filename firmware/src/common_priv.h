/* Private to the firmware's sources (not installed, not in the bindings'
 * cdef): small helpers the tick calls often enough that a call costs. */
#ifndef TWIP_COMMON_PRIV_H
#define TWIP_COMMON_PRIV_H
#include <math.h>
#include <stdbool.h>
#include <stdint.h>

/* twip_isfinite, inline: the tick validates dozens of values, and the calls of
 * the exported function cost about 240 host instructions of a typical tick of
 * about 5,000 (docs/target.md). */
static inline bool twip_finite(float x)
{
  return isfinite(x) != 0;
}

/* x limited to [lo, hi] (lo <= hi); a NaN x stays NaN (both comparisons false). */
static inline float twip_clampf(float x, float lo, float hi)
{
  return x < lo ? lo : (x > hi ? hi : x);
}

/* twip_tick_diff (tick.h), inline: the tick compares ticks several times (the
 * supervisor's context alone is built a few times per tick). */
static inline int32_t tick_diff(uint32_t a, uint32_t b)
{
  const uint32_t d = a - b; /* modulo 2^32 */
  /* two's complement without an implementation-defined conversion */
  return (d <= (uint32_t)INT32_MAX) ? (int32_t)d : -(int32_t)(~d) - 1;
}

#endif /* TWIP_COMMON_PRIV_H */
