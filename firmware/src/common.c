#include "twip/common.h"

#include <math.h>

const twip_plant_params_t twip_plant_params_default = {
  .m_kg = 2.0f,
  .mw_kg = 0.03f,
  .r_m = 0.04f,
  .l_m = 0.1f,
  .jw_kgm2 = 3.17e-5f,
  .jtheta_kgm2 = 0.003f,
  .jdelta_kgm2 = 0.002f,
  .d_m = 0.17f,
  .g_mps2 = 9.8f,
};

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
  default: return "unknown status";
  }
}

bool twip_isfinite(float x)
{
  return isfinite(x) != 0;
}

float twip_wrap_pi(float a_rad)
{
  static const float pi = 3.14159265358979f;
  static const float two_pi = 6.28318530717959f;
  if (!twip_isfinite(a_rad)) {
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
