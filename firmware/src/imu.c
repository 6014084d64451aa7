#include "twip/imu.h"

const twip_imu_cfg_t twip_imu_cfg_default = {
  .gyro_fs_sel = 1u,
  .accel_fs_sel = 1u,
  .axis_map = {0, 1, 2},
  .axis_sign = {1, 1, 1},
};

/* LSB per deg/s for FS_SEL 0..3 and LSB per g for AFS_SEL 0..3 (datasheet). */
static const float k_gyro_lsb_per_dps[4] = {131.0f, 65.5f, 32.8f, 16.4f};
static const float k_accel_lsb_per_g[4] = {16384.0f, 8192.0f, 4096.0f, 2048.0f};
static const float k_deg_to_rad = 0.0174532925199433f;

static int16_t be16(const uint8_t *p)
{
  uint16_t u = (uint16_t)(((uint16_t)p[0] << 8) | (uint16_t)p[1]);
  /* two's complement without implementation-defined conversion */
  int32_t s = (u >= 32768u) ? ((int32_t)u - 65536) : (int32_t)u;
  return (int16_t)s;
}

static twip_status_t check_cfg(const twip_imu_cfg_t *cfg)
{
  if (cfg->gyro_fs_sel > TWIP_IMU_FS_SEL_MAX || cfg->accel_fs_sel > TWIP_IMU_FS_SEL_MAX) {
    return TWIP_ERR_RANGE;
  }
  unsigned seen = 0u;
  for (int i = 0; i < 3; ++i) {
    int m = cfg->axis_map[i];
    int s = cfg->axis_sign[i];
    if (m < 0 || m > 2 || (s != 1 && s != -1)) {
      return TWIP_ERR_INVALID;
    }
    seen |= 1u << (unsigned)m;
  }
  if (seen != 7u) {
    return TWIP_ERR_INVALID;
  }
  return TWIP_OK;
}

twip_status_t twip_imu_init(twip_imu_t *ctx, const twip_imu_cfg_t *cfg)
{
  if (ctx == NULL || cfg == NULL) {
    return TWIP_ERR_NULL;
  }
  twip_status_t st = check_cfg(cfg);
  if (st != TWIP_OK) {
    return st;
  }
  ctx->cfg = *cfg;
  ctx->gyro_radps_per_lsb = k_deg_to_rad / k_gyro_lsb_per_dps[cfg->gyro_fs_sel];
  ctx->accel_mps2_per_lsb = TWIP_IMU_G0_MPS2 / k_accel_lsb_per_g[cfg->accel_fs_sel];
  return TWIP_OK;
}

twip_status_t twip_imu_decode(const twip_imu_t *ctx, const uint8_t burst[TWIP_IMU_BURST_LEN],
                              twip_imu_sample_t *out)
{
  if (ctx == NULL || burst == NULL || out == NULL) {
    return TWIP_ERR_NULL;
  }
  if (!(ctx->gyro_radps_per_lsb > 0.0f) || !(ctx->accel_mps2_per_lsb > 0.0f) ||
      check_cfg(&ctx->cfg) != TWIP_OK) {
    return TWIP_ERR_STATE;
  }
  int16_t raw_acc[3];
  int16_t raw_gyr[3];
  for (int i = 0; i < 3; ++i) {
    raw_acc[i] = be16(&burst[2 * i]);
    raw_gyr[i] = be16(&burst[8 + 2 * i]);
  }
  int16_t raw_temp = be16(&burst[6]);

  twip_imu_sample_t s;
  s.saturated_mask = 0u;
  for (int i = 0; i < 3; ++i) {
    int m = ctx->cfg.axis_map[i];
    float sg = (float)ctx->cfg.axis_sign[i];
    int16_t a = raw_acc[m];
    int16_t g = raw_gyr[m];
    s.accel_mps2[i] = sg * (float)a * ctx->accel_mps2_per_lsb;
    s.gyro_radps[i] = sg * (float)g * ctx->gyro_radps_per_lsb;
    if (a == INT16_MIN || a == INT16_MAX) {
      s.saturated_mask = (uint8_t)(s.saturated_mask | (1u << (unsigned)i));
    }
    if (g == INT16_MIN || g == INT16_MAX) {
      s.saturated_mask = (uint8_t)(s.saturated_mask | (1u << (unsigned)(i + 3)));
    }
  }
  s.temp_degc = (float)raw_temp / 340.0f + 36.53f;
  *out = s;
  return TWIP_OK;
}

float twip_imu_gyro_radps_per_lsb(const twip_imu_t *ctx)
{
  return (ctx == NULL) ? 0.0f : ctx->gyro_radps_per_lsb;
}

float twip_imu_accel_mps2_per_lsb(const twip_imu_t *ctx)
{
  return (ctx == NULL) ? 0.0f : ctx->accel_mps2_per_lsb;
}
