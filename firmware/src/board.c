/**
 * @file board.c
 * @brief MPU-6050 start-up over the board's I2C interface and the still-rig
 *        gyro-bias calibration. See board.h.
 */
#include "twip/board.h"
#include "common_priv.h"

#include <math.h>

const twip_mpu_boot_cfg_t twip_mpu_boot_cfg_default = {
  .smplrt_div = 4u,
  .dlpf_cfg = 3u,
  .gyro_fs_sel = 1u,
  .accel_fs_sel = 1u,
  .attempts = 3u,
  .reset_polls = 10u,
};

const twip_gyrocal_cfg_t twip_gyrocal_cfg_default = {
  .n_samples = 200u,
  .max_spread_radps = 0.05f,
  .max_accel_dev_mps2 = 1.5f, /* per-unit offset (<= 80 mg) + scale (<= 3 %) stay inside */
  .max_bias_radps = 0.34906585f, /* 20 deg/s */
  .g_mps2 = 9.81f,
};

twip_status_t twip_mpu_boot_cfg_check(const twip_mpu_boot_cfg_t *cfg)
{
  if (cfg == NULL) {
    return TWIP_ERR_NULL;
  }
  if (cfg->dlpf_cfg > (uint8_t)TWIP_MPU_DLPF_MAX || cfg->gyro_fs_sel > (uint8_t)TWIP_IMU_FS_SEL_MAX ||
      cfg->accel_fs_sel > (uint8_t)TWIP_IMU_FS_SEL_MAX || cfg->attempts < 1u ||
      cfg->attempts > 10u || cfg->reset_polls < 1u || cfg->reset_polls > 100u) {
    return TWIP_ERR_RANGE;
  }
  return TWIP_OK;
}

/* One attempt's bookkeeping. */
typedef struct {
  const twip_board_t *b;
  twip_mpu_boot_info_t *info;
} bus_t;

static bool wr(bus_t *bus, uint8_t reg, uint8_t value)
{
  bus->info->n_writes++;
  const bool ok = bus->b->i2c_write(bus->b->user, (uint8_t)TWIP_MPU_I2C_ADDR, reg, &value, 1u);
  if (!ok) {
    bus->info->n_nacks++;
    bus->info->failed_reg = reg;
  }
  return ok;
}

static bool rd(bus_t *bus, uint8_t reg, uint8_t *data, uint16_t len)
{
  bus->info->n_reads++;
  const bool ok = bus->b->i2c_read(bus->b->user, (uint8_t)TWIP_MPU_I2C_ADDR, reg, data, len);
  if (!ok) {
    bus->info->n_nacks++;
    bus->info->failed_reg = reg;
  }
  return ok;
}

/* One pass of the sequence; returns a TWIP_BOOT_ERR_* code. */
static uint8_t boot_once(bus_t *bus, const twip_mpu_boot_cfg_t *c)
{
  twip_mpu_boot_info_t *info = bus->info;
  if (!wr(bus, TWIP_MPU_REG_PWR_MGMT_1, TWIP_MPU_PWR_RESET)) {
    return TWIP_BOOT_ERR_NO_DEVICE;
  }
  bool cleared = false;
  for (uint8_t i = 0u; i < c->reset_polls && !cleared; i++) {
    if (bus->b->delay_ms != NULL) {
      bus->b->delay_ms(bus->b->user, 10u); /* the reset takes up to 100 ms */
    }
    uint8_t pwr = 0xFFu;
    if (!rd(bus, TWIP_MPU_REG_PWR_MGMT_1, &pwr, 1u)) {
      return TWIP_BOOT_ERR_NO_DEVICE;
    }
    cleared = (pwr & (uint8_t)TWIP_MPU_PWR_RESET) == 0u;
  }
  if (!cleared) {
    info->failed_reg = TWIP_MPU_REG_PWR_MGMT_1;
    return TWIP_BOOT_ERR_RESET_TIMEOUT;
  }
  if (!wr(bus, TWIP_MPU_REG_PWR_MGMT_1, TWIP_MPU_PWR_CLK_PLL_X)) {
    return TWIP_BOOT_ERR_NO_DEVICE;
  }
  uint8_t who = 0u;
  if (!rd(bus, TWIP_MPU_REG_WHO_AM_I, &who, 1u)) {
    return TWIP_BOOT_ERR_NO_DEVICE;
  }
  info->who_am_i = who;
  if (who != (uint8_t)TWIP_MPU_WHO_AM_I_VALUE) {
    info->failed_reg = TWIP_MPU_REG_WHO_AM_I;
    return TWIP_BOOT_ERR_WRONG_ID;
  }
  const uint8_t want[4] = {c->smplrt_div, c->dlpf_cfg,
                           (uint8_t)(c->gyro_fs_sel << TWIP_MPU_FS_SHIFT),
                           (uint8_t)(c->accel_fs_sel << TWIP_MPU_FS_SHIFT)};
  for (uint8_t i = 0u; i < 4u; i++) {
    if (!wr(bus, (uint8_t)(TWIP_MPU_REG_SMPLRT_DIV + i), want[i])) {
      return TWIP_BOOT_ERR_NO_DEVICE;
    }
  }
  uint8_t got[4] = {0u, 0u, 0u, 0u};
  if (!rd(bus, TWIP_MPU_REG_SMPLRT_DIV, got, 4u)) {
    return TWIP_BOOT_ERR_NO_DEVICE;
  }
  for (uint8_t i = 0u; i < 4u; i++) {
    if (got[i] != want[i]) {
      info->failed_reg = (uint8_t)(TWIP_MPU_REG_SMPLRT_DIV + i);
      return TWIP_BOOT_ERR_VERIFY;
    }
  }
  uint8_t pwr = 0u;
  if (!rd(bus, TWIP_MPU_REG_PWR_MGMT_1, &pwr, 1u)) {
    return TWIP_BOOT_ERR_NO_DEVICE;
  }
  if (pwr != (uint8_t)TWIP_MPU_PWR_CLK_PLL_X) {
    info->failed_reg = TWIP_MPU_REG_PWR_MGMT_1;
    return TWIP_BOOT_ERR_VERIFY;
  }
  return TWIP_BOOT_ERR_NONE;
}

twip_status_t twip_mpu_boot_run(const twip_board_t *board, const twip_mpu_boot_cfg_t *cfg,
                                twip_mpu_boot_info_t *info)
{
  if (info == NULL) {
    return TWIP_ERR_NULL;
  }
  const twip_mpu_boot_info_t zero = {0};
  if (board == NULL || cfg == NULL || board->i2c_write == NULL || board->i2c_read == NULL) {
    *info = zero;
    info->state = TWIP_BOOT_FAILED;
    info->error = TWIP_BOOT_ERR_CONFIG;
    info->status = TWIP_ERR_NULL;
    return TWIP_ERR_NULL;
  }
  const twip_status_t cst = twip_mpu_boot_cfg_check(cfg);
  if (cst != TWIP_OK) {
    *info = zero;
    info->state = TWIP_BOOT_FAILED;
    info->error = TWIP_BOOT_ERR_CONFIG;
    info->status = cst;
    return cst;
  }
  *info = zero;
  bus_t bus = {board, info};
  uint8_t err = TWIP_BOOT_ERR_NONE;
  for (uint8_t a = 0u; a < cfg->attempts; a++) {
    info->attempts = (uint8_t)(a + 1u);
    err = boot_once(&bus, cfg);
    if (err == TWIP_BOOT_ERR_NONE || err == TWIP_BOOT_ERR_WRONG_ID) {
      break;
    }
  }
  info->error = err;
  twip_status_t st = TWIP_OK;
  switch (err) {
  case TWIP_BOOT_ERR_NONE: st = TWIP_OK; break;
  case TWIP_BOOT_ERR_NO_DEVICE: st = TWIP_ERR_NOT_FOUND; break;
  case TWIP_BOOT_ERR_WRONG_ID: st = TWIP_ERR_INVALID; break;
  default: st = TWIP_ERR_STATE; break;
  }
  info->state = (st == TWIP_OK) ? (uint8_t)TWIP_BOOT_OK : (uint8_t)TWIP_BOOT_FAILED;
  if (st == TWIP_OK) {
    info->failed_reg = 0u;
  }
  info->status = st;
  return st;
}

/* ---- gyro calibration ------------------------------------------------------ */
static void window_clear(twip_gyrocal_t *ctx)
{
  ctx->count = 0u;
  ctx->sum_norm_mps2 = 0.0f;
  for (int i = 0; i < 3; i++) {
    ctx->sum_accel_mps2[i] = 0.0f;
    ctx->sum_radps[i] = 0.0f;
    ctx->min_radps[i] = 0.0f;
    ctx->max_radps[i] = 0.0f;
  }
}

twip_status_t twip_gyrocal_init(twip_gyrocal_t *ctx, const twip_gyrocal_cfg_t *cfg)
{
  if (ctx == NULL || cfg == NULL) {
    return TWIP_ERR_NULL;
  }
  if (!twip_finite(cfg->max_spread_radps) || !twip_finite(cfg->max_accel_dev_mps2) ||
      !twip_finite(cfg->max_bias_radps) || !twip_finite(cfg->g_mps2)) {
    return TWIP_ERR_NAN;
  }
  if (cfg->n_samples == 0u || cfg->n_samples > 1000000u || cfg->max_spread_radps <= 0.0f ||
      cfg->max_accel_dev_mps2 <= 0.0f || cfg->max_bias_radps <= 0.0f || cfg->g_mps2 <= 0.0f) {
    return TWIP_ERR_RANGE;
  }
  const twip_gyrocal_t zero = {0};
  *ctx = zero;
  ctx->cfg = *cfg;
  ctx->state = TWIP_CAL_IDLE;
  ctx->accel_norm_mps2 = cfg->g_mps2;
  return TWIP_OK;
}

twip_status_t twip_gyrocal_start(twip_gyrocal_t *ctx)
{
  if (ctx == NULL) {
    return TWIP_ERR_NULL;
  }
  window_clear(ctx);
  ctx->restarts = 0u;
  ctx->state = TWIP_CAL_RUNNING;
  return TWIP_OK;
}

static void restart(twip_gyrocal_t *ctx)
{
  if (ctx->count > 0u) {
    ctx->restarts++;
  }
  window_clear(ctx);
}

twip_status_t twip_gyrocal_update(twip_gyrocal_t *ctx, const twip_imu_sample_t *s)
{
  if (ctx == NULL) {
    return TWIP_ERR_NULL;
  }
  if (ctx->state != TWIP_CAL_RUNNING) {
    return TWIP_OK;
  }
  if (s == NULL) {
    restart(ctx);
    return TWIP_OK;
  }
  float f2 = 0.0f;
  for (int i = 0; i < 3; i++) {
    if (!twip_finite(s->gyro_radps[i]) || !twip_finite(s->accel_mps2[i])) {
      restart(ctx);
      return TWIP_ERR_NAN;
    }
    f2 += s->accel_mps2[i] * s->accel_mps2[i];
  }
  const twip_gyrocal_cfg_t *c = &ctx->cfg;
  if (fabsf(sqrtf(f2) - c->g_mps2) > c->max_accel_dev_mps2 || s->saturated_mask != 0u) {
    restart(ctx); /* moving (or knocked): start the window again */
    return TWIP_OK;
  }
  if (ctx->count == 0u) {
    for (int i = 0; i < 3; i++) {
      ctx->min_radps[i] = s->gyro_radps[i];
      ctx->max_radps[i] = s->gyro_radps[i];
    }
  }
  bool moved = false;
  for (int i = 0; i < 3; i++) {
    const float g = s->gyro_radps[i];
    const float lo = (g < ctx->min_radps[i]) ? g : ctx->min_radps[i];
    const float hi = (g > ctx->max_radps[i]) ? g : ctx->max_radps[i];
    if (hi - lo > c->max_spread_radps) {
      moved = true;
    }
  }
  if (moved) {
    restart(ctx);
    /* this sample starts the new window */
    for (int i = 0; i < 3; i++) {
      ctx->min_radps[i] = s->gyro_radps[i];
      ctx->max_radps[i] = s->gyro_radps[i];
    }
  }
  for (int i = 0; i < 3; i++) {
    const float g = s->gyro_radps[i];
    ctx->min_radps[i] = (g < ctx->min_radps[i]) ? g : ctx->min_radps[i];
    ctx->max_radps[i] = (g > ctx->max_radps[i]) ? g : ctx->max_radps[i];
    ctx->sum_radps[i] += g;
    ctx->sum_accel_mps2[i] += s->accel_mps2[i];
  }
  ctx->sum_norm_mps2 += sqrtf(f2);
  ctx->count++;
  if (ctx->count >= c->n_samples) {
    const float n = (float)ctx->count;
    bool plausible = true;
    ctx->accel_norm_mps2 = ctx->sum_norm_mps2 / n;
    for (int i = 0; i < 3; i++) {
      ctx->accel_mean_mps2[i] = ctx->sum_accel_mps2[i] / n;
      ctx->bias_radps[i] = ctx->sum_radps[i] / n;
      if (fabsf(ctx->bias_radps[i]) > c->max_bias_radps) {
        plausible = false;
      }
    }
    ctx->state = plausible ? (uint8_t)TWIP_CAL_DONE : (uint8_t)TWIP_CAL_FAILED;
  }
  return TWIP_OK;
}

uint8_t twip_gyrocal_state(const twip_gyrocal_t *ctx)
{
  return (ctx != NULL) ? ctx->state : (uint8_t)TWIP_CAL_IDLE;
}
