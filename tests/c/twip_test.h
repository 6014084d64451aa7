/* Shared helpers of the C unit tests (cmocka): a firmware object fed with
 * hand-made raw inputs, like a board that configured the MPU-6050 itself
 * (IMU_BOOT_REQ = 0), as tests/firmware/test_firmware.py does from Python. */
#ifndef TWIP_TEST_H
#define TWIP_TEST_H

#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include <math.h>
#include <string.h>

#include "twip/twip.h"

#define TT_G0 9.80665f
#define TT_ACC_LSB_PER_G 8192.0f   /* default ACCEL_FS_SEL = 1 (+-4 g) */
#define TT_GYRO_LSB_PER_DPS 65.5f  /* default FS_SEL = 1 (+-500 deg/s) */
#define TT_DEG_PER_RAD 57.29577951f

/* the default anchor layout (uwb.h) */
static const float tt_anchor[TWIP_UWB_N_ANCHORS][3] = {
  {6.0f, 6.0f, 2.0f}, {-6.0f, 6.0f, 2.5f}, {-6.0f, -6.0f, 2.0f}, {6.0f, -6.0f, 2.5f}};

static inline int16_t tt_i16(float v)
{
  const float r = roundf(v);
  return (int16_t)(r > 32767.0f ? 32767.0f : (r < -32768.0f ? -32768.0f : r));
}

static inline void tt_put16(uint8_t *p, int16_t v)
{
  const uint16_t u = (uint16_t)v;
  p[0] = (uint8_t)(u >> 8);
  p[1] = (uint8_t)(u & 0xFFu);
}

/* An MPU-6050 burst (0x3B..0x48) of the given specific force and rates. */
static inline void tt_burst(uint8_t b[TWIP_IMU_BURST_LEN], const float acc_mps2[3],
                            const float gyro_radps[3])
{
  for (int i = 0; i < 3; i++) {
    tt_put16(&b[2 * i], tt_i16(acc_mps2[i] / TT_G0 * TT_ACC_LSB_PER_G));
    tt_put16(&b[8 + 2 * i], tt_i16(gyro_radps[i] * TT_DEG_PER_RAD * TT_GYRO_LSB_PER_DPS));
  }
  tt_put16(&b[6], tt_i16((25.0f - 36.53f) * 340.0f));
}

/* A still vehicle tilted by theta (positive leaning forward). */
static inline void tt_tilted(uint8_t b[TWIP_IMU_BURST_LEN], float theta)
{
  const float acc[3] = {-TT_G0 * sinf(theta), 0.0f, TT_G0 * cosf(theta)};
  const float gyro[3] = {0.0f, 0.0f, 0.0f};
  tt_burst(b, acc, gyro);
}

/* The firmware object of a test (static storage: it is large) and its tick. */
static twip_fw_t tt_fw;
static uint32_t tt_k;
static bool tt_no_uwb; /* true: tt_feed delivers no UWB range */

static inline void tt_new_fw(void)
{
  twip_cfg_t cfg;
  twip_cfg_defaults(&cfg);
  cfg.imu_boot_req = 0u;
  assert_int_equal(twip_init(&tt_fw, &cfg), TWIP_OK);
  tt_k = 0u;
  tt_no_uwb = false;
}

/* ticks control ticks at tilt theta; UWB ranges from (0, 0, 0.19) every 20th tick. */
static inline twip_outputs_t tt_feed(float theta, uint32_t ticks, uint8_t imu_ok)
{
  twip_inputs_t in;
  twip_outputs_t out;
  memset(&in, 0, sizeof in);
  memset(&out, 0, sizeof out);
  const float pos[3] = {0.0f, 0.0f, 0.19f};
  for (uint32_t n = 0; n < ticks; n++) {
    in.tick = tt_k;
    in.imu_ok = imu_ok;
    tt_tilted(in.imu_burst, theta);
    in.uwb_new_mask = 0u;
    if (!tt_no_uwb && tt_k % 20u == 0u) {
      for (int i = 0; i < TWIP_UWB_N_ANCHORS; i++) {
        const float dx = pos[0] - tt_anchor[i][0];
        const float dy = pos[1] - tt_anchor[i][1];
        const float dz = pos[2] - tt_anchor[i][2];
        in.uwb_range_m[i] = sqrtf(dx * dx + dy * dy + dz * dz);
      }
      in.uwb_new_mask = 0xFu;
    }
    (void)twip_step(&tt_fw, &in, &out);
    tt_k++;
  }
  return out;
}

static inline float tt_param(const char *name)
{
  const int32_t i = twip_param_index(name);
  assert_true(i >= 0);
  float v = NAN;
  assert_int_equal(twip_param_read(&tt_fw, (uint32_t)i, &v), TWIP_OK);
  return v;
}

static inline twip_status_t tt_set(const char *name, float value)
{
  const int32_t i = twip_param_index(name);
  assert_true(i >= 0);
  return twip_param_write(&tt_fw, (uint32_t)i, value);
}

#endif /* TWIP_TEST_H */
