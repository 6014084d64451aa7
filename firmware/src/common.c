#include "twip/common.h"
#include "common_priv.h"

#include <math.h>

const twip_plant_params_t twip_plant_params_default = TWIP_PLANT_PARAMS_TABLE1;

const char *twip_status_str(int status)
{
  switch (status) {
  case TWIP_OK: return "ok";
  case TWIP_ERR_NULL: return "null pointer";
  case TWIP_ERR_NAN: return "value is NaN or infinite";
  case TWIP_ERR_RANGE: return "value out of range";
  case TWIP_ERR_INVALID: return "malformed or inconsistent input";
  case TWIP_ERR_DEGENERATE: return "degenerate geometry or numerics";
  case TWIP_ERR_STATE: return "not allowed in the current state";
  case TWIP_ERR_NOT_FOUND: return "not found";
  case TWIP_ERR_TYPE: return "wrong type";
  case TWIP_ERR_UNAVAILABLE: return "not available in this build";
  default: return "unknown status";
  }
}

bool twip_isfinite(float x)
{
  return twip_finite(x);
}

float twip_wrap_pi(float a_rad)
{
  static const float pi = 3.14159265358979f;
  static const float two_pi = 6.28318530717959f;
  if (!twip_finite(a_rad)) {
    return a_rad;
  }
  if (a_rad > pi || a_rad <= -pi) {
    a_rad = fmodf(a_rad + pi, two_pi);
    if (a_rad <= 0.0f) {
      a_rad += two_pi;
    }
    a_rad -= pi;
  }
  return a_rad;
}
