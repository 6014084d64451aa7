/* Private to the firmware's sources (not installed, not in the bindings'
 * cdef): small helpers the tick calls often enough that a call costs. */
#ifndef TWIP_COMMON_PRIV_H
#define TWIP_COMMON_PRIV_H
#include <math.h>
#include <stdbool.h>

/* twip_isfinite, inline: the tick validates dozens of values, and the calls of
 * the exported function cost about 240 host instructions of a typical tick of
 * about 5,000 (docs/target.md). */
static inline bool twip_finite(float x)
{
  return isfinite(x) != 0;
}

#endif /* TWIP_COMMON_PRIV_H */
