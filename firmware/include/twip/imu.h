/**
 * @file imu.h
 * @brief MPU-6050 burst decoder: the 14 data bytes of registers 0x3B..0x48
 *        (ACCEL_X/Y/Z, TEMP, GYRO_X/Y/Z, each a big-endian two's-complement
 *        int16) into SI units in the vehicle's body axes.
 *
 * Scales (MPU-6050 datasheet PS-MPU-6000A p.12-13):
 *   gyro_fs_sel  0..3 = +-250/500/1000/2000 deg/s = 131/65.5/32.8/16.4 LSB per deg/s
 *   accel_fs_sel 0..3 = +-2/4/8/16 g           = 16384/8192/4096/2048 LSB per g,
 *   with 1 g = 9.80665 m/s^2 (TWIP_IMU_G0_MPS2; the simulator encodes with it).
 * Temperature: T = raw/340 + 36.53 degC (register map 4.18).
 *
 * Mount: body axis i = axis_sign[i] * sensor axis axis_map[i]. axis_map must
 * be a permutation of {0,1,2} and every axis_sign +1 or -1, else the config is
 * refused with TWIP_ERR_INVALID. Body axes: x forward, y left, z up along the
 * body (axle -> CoM); the pitch rate (tilt rate) is body gyro y.
 *
 * Saturation is information, not an error: a channel whose raw value is
 * -32768 or +32767 sets its bit in saturated_mask. The bits are in BODY axes
 * (after the mount remap) so that bit i always describes accel_mps2[i] /
 * gyro_radps[i - 3] of the same sample.
 */
#ifndef TWIP_IMU_H
#define TWIP_IMU_H
#include "twip/common.h"

/** Length of one ACCEL_XOUT_H..GYRO_ZOUT_L burst read. */
#define TWIP_IMU_BURST_LEN 14

/** Bits of twip_imu_sample_t.saturated_mask, and the standard gravity used. */
enum {
  TWIP_IMU_SAT_ACCEL_X = 1,
  TWIP_IMU_SAT_ACCEL_Y = 2,
  TWIP_IMU_SAT_ACCEL_Z = 4,
  TWIP_IMU_SAT_GYRO_X = 8,
  TWIP_IMU_SAT_GYRO_Y = 16,
  TWIP_IMU_SAT_GYRO_Z = 32,
  TWIP_IMU_FS_SEL_MAX = 3,
  TWIP_IMU_BURST_NBYTES = TWIP_IMU_BURST_LEN /**< the same value, visible to cffi */
};

/** Standard gravity used for the accelerometer's LSB/g scale (m/s^2). */
#define TWIP_IMU_G0_MPS2 9.80665f

/** Configuration of one MPU-6050 (matches what was written to 0x1B/0x1C). */
typedef struct {
  uint8_t gyro_fs_sel;  /**< GYRO_CONFIG FS_SEL, 0..3 */
  uint8_t accel_fs_sel; /**< ACCEL_CONFIG AFS_SEL, 0..3 */
  int8_t axis_map[3];   /**< body axis i is sensor axis axis_map[i] ... */
  int8_t axis_sign[3];  /**< ... times axis_sign[i] (+1 or -1) */
} twip_imu_cfg_t;

/** Defaults: +-500 deg/s, +-4 g, identity mount. */
extern const twip_imu_cfg_t twip_imu_cfg_default;

/** Decoder context (caller-owned). */
typedef struct {
  twip_imu_cfg_t cfg;
  float gyro_radps_per_lsb;  /**< 0 until a successful init */
  float accel_mps2_per_lsb;  /**< 0 until a successful init */
} twip_imu_t;

/** One decoded sample in body axes. */
typedef struct {
  float accel_mps2[3];    /**< specific force, body x, y, z */
  float gyro_radps[3];    /**< angular rate, body x, y, z */
  float temp_degc;        /**< die temperature */
  uint8_t saturated_mask; /**< TWIP_IMU_SAT_* bits, body axes */
} twip_imu_sample_t;

/**
 * Validate cfg and set up ctx. NULL -> TWIP_ERR_NULL; fs_sel > 3 ->
 * TWIP_ERR_RANGE; bad mount -> TWIP_ERR_INVALID. On error ctx is untouched.
 */
twip_status_t twip_imu_init(twip_imu_t *ctx, const twip_imu_cfg_t *cfg);

/**
 * Decode one burst. NULL -> TWIP_ERR_NULL; a ctx that was never initialised
 * -> TWIP_ERR_STATE. Every 14-byte pattern is a valid reading, so no other
 * error exists; out is only written on TWIP_OK.
 */
twip_status_t twip_imu_decode(const twip_imu_t *ctx, const uint8_t burst[TWIP_IMU_BURST_LEN],
                              twip_imu_sample_t *out);

/** Gyro scale of the current config in rad/s per LSB (0 for NULL). */
float twip_imu_gyro_radps_per_lsb(const twip_imu_t *ctx);

/** Accel scale of the current config in m/s^2 per LSB (0 for NULL). */
float twip_imu_accel_mps2_per_lsb(const twip_imu_t *ctx);

#endif /* TWIP_IMU_H */
