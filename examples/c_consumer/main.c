/* A board's main loop in miniature: initialise the firmware with its defaults,
 * step it one second on a still, level IMU, arm it and balance for a second.
 * Prints nothing; exits 0 when every call did what the API says, 1 otherwise. */
#include <string.h>

#include "twip/twip.h"

static twip_fw_t fw; /* large: static storage, as on the MCU */

static void level_burst(uint8_t b[TWIP_IMU_BURST_LEN])
{
  memset(b, 0, TWIP_IMU_BURST_LEN);
  b[4] = 0x20; /* ACCEL_Z = 8192 LSB = 1 g at the default +-4 g */
}

int main(void)
{
  twip_cfg_t cfg;
  twip_cfg_defaults(&cfg);
  cfg.imu_boot_req = 0u; /* this board configured the MPU-6050 itself */
  if (twip_init(&fw, &cfg) != TWIP_OK) {
    return 1;
  }
  twip_inputs_t in;
  twip_outputs_t out;
  memset(&in, 0, sizeof in);
  const uint32_t ticks = (uint32_t)cfg.rate_hz; /* one second */
  for (uint32_t k = 0; k < 2u * ticks; k++) {
    if (k == ticks) {
      if (twip_arm(&fw, true) != TWIP_OK || twip_set_mode(&fw, TWIP_MODE_BALANCE) != TWIP_OK) {
        return 1;
      }
    }
    in.tick = k;
    in.imu_ok = 1u;
    level_burst(in.imu_burst);
    if (twip_step(&fw, &in, &out) != TWIP_OK) {
      return 1;
    }
  }
  return (twip_get_mode(&fw) == TWIP_MODE_BALANCE && (out.flags & TWIP_FLAG_ARMED) != 0u) ? 0 : 1;
}
