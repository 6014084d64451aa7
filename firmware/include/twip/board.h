/**
 * @file board.h
 * @brief The board's I2C interface, the MPU-6050 start-up sequence and the
 *        gyro-bias calibration run while the vehicle is held still.
 *
 * Start-up (twip_mpu_boot_run; twip_imu_boot() in twip.h runs it for a
 * firmware object, like a real main() before the control timer starts):
 *   1. write PWR_MGMT_1 (0x6B) = 0x80        DEVICE_RESET
 *   2. read  PWR_MGMT_1 until bit 7 clears   (at most reset_polls reads;
 *      board->delay_ms(10) between them when the board provides it)
 *   3. write PWR_MGMT_1 = 0x01                wake, CLKSEL = 1 (PLL, X gyro)
 *   4. read  WHO_AM_I (0x75)                  must be 0x68
 *   5. write SMPLRT_DIV (0x19) = smplrt_div
 *      write CONFIG (0x1A)     = dlpf_cfg
 *      write GYRO_CONFIG (0x1B)  = gyro_fs_sel << 3
 *      write ACCEL_CONFIG (0x1C) = accel_fs_sel << 3
 *   6. read 0x19..0x1C (one 4-byte burst) and PWR_MGMT_1; every byte must be
 *      what was written.
 * Each register access is one I2C transaction. A NACK, a reset that never
 * clears or a read-back mismatch restarts the whole sequence, at most
 * `attempts` times in all; a wrong WHO_AM_I fails at once (a different chip
 * does not become an MPU-6050 by retrying). Register numbers and bits: MPU-6000/
 * MPU-6050 Register Map RM-MPU-6000A-00 rev 4.2, sections 4.2-4.4, 4.28, 4.32.
 *
 * Calibration (twip_gyrocal_*): averages the body-axis gyro over a window of
 * n_samples good IMU samples while checking stillness: every axis' gyro
 * spread (max - min within the window) <= max_spread_radps and
 * ||f| - g| <= max_accel_dev_mps2. Motion (or an IMU failure) restarts the
 * window. At the window's end the mean is the bias; a bias component above
 * max_bias_radps fails the calibration (latched until restarted).
 */
#ifndef TWIP_BOARD_H
#define TWIP_BOARD_H
#include "twip/common.h"
#include "twip/imu.h"

/** MPU-6050 register numbers and values used at start-up. */
enum {
  TWIP_MPU_I2C_ADDR = 0x68,      /**< 7-bit address with AD0 low */
  TWIP_MPU_REG_SMPLRT_DIV = 0x19,
  TWIP_MPU_REG_CONFIG = 0x1A,
  TWIP_MPU_REG_GYRO_CONFIG = 0x1B,
  TWIP_MPU_REG_ACCEL_CONFIG = 0x1C,
  TWIP_MPU_REG_ACCEL_XOUT_H = 0x3B,
  TWIP_MPU_REG_PWR_MGMT_1 = 0x6B,
  TWIP_MPU_REG_WHO_AM_I = 0x75,
  TWIP_MPU_WHO_AM_I_VALUE = 0x68,
  TWIP_MPU_PWR_RESET = 0x80,     /**< PWR_MGMT_1 DEVICE_RESET */
  TWIP_MPU_PWR_SLEEP = 0x40,     /**< PWR_MGMT_1 SLEEP */
  TWIP_MPU_PWR_CLK_PLL_X = 0x01, /**< PWR_MGMT_1 CLKSEL = PLL with X gyro, awake */
  TWIP_MPU_DLPF_MAX = 6,
  TWIP_MPU_FS_SHIFT = 3
};

/** Outcome of the start-up (twip_mpu_boot_info_t.state). */
enum {
  TWIP_BOOT_NONE = 0,   /**< never run */
  TWIP_BOOT_OK = 1,     /**< configured and verified */
  TWIP_BOOT_FAILED = 2  /**< see error */
};

/** Why the start-up failed (twip_mpu_boot_info_t.error). */
enum {
  TWIP_BOOT_ERR_NONE = 0,
  TWIP_BOOT_ERR_NO_DEVICE = 1,     /**< the bus NACKed / is dead on every attempt */
  TWIP_BOOT_ERR_WRONG_ID = 2,      /**< WHO_AM_I was not 0x68 (who_am_i holds it) */
  TWIP_BOOT_ERR_RESET_TIMEOUT = 3, /**< DEVICE_RESET never cleared */
  TWIP_BOOT_ERR_VERIFY = 4,        /**< a configured register read back differently */
  TWIP_BOOT_ERR_CONFIG = 5         /**< the requested configuration is invalid */
};

/** I2C write of len bytes starting at register reg; false = NACK / bus error. */
typedef bool (*twip_i2c_write_fn)(void *user, uint8_t dev_addr, uint8_t reg,
                                  const uint8_t *data, uint16_t len);
/** I2C read of len bytes starting at register reg (auto-increment); false = failure. */
typedef bool (*twip_i2c_read_fn)(void *user, uint8_t dev_addr, uint8_t reg, uint8_t *data,
                                 uint16_t len);
/** Busy-wait ms milliseconds (may be NULL: no waiting, e.g. in simulation). */
typedef void (*twip_delay_ms_fn)(void *user, uint32_t ms);

/** The board's peripherals used at start-up; user is passed to every call. */
typedef struct {
  twip_i2c_write_fn i2c_write;
  twip_i2c_read_fn i2c_read;
  twip_delay_ms_fn delay_ms; /**< optional */
  void *user;
} twip_board_t;

/** What the start-up writes (IMU_DLPF, IMU_SMPLRT_DIV, IMU_GYRO_FS, IMU_ACC_FS). */
typedef struct {
  uint8_t smplrt_div;   /**< SMPLRT_DIV: sample rate = gyro output rate / (1 + div) */
  uint8_t dlpf_cfg;     /**< CONFIG DLPF_CFG 0..6 (0: gyro 8 kHz, 256 Hz; 1..6: 1 kHz) */
  uint8_t gyro_fs_sel;  /**< GYRO_CONFIG FS_SEL 0..3 */
  uint8_t accel_fs_sel; /**< ACCEL_CONFIG AFS_SEL 0..3 */
  uint8_t attempts;     /**< whole-sequence tries, 1..10 */
  uint8_t reset_polls;  /**< PWR_MGMT_1 reads waiting for the reset to clear, 1..100 */
} twip_mpu_boot_cfg_t;

/** Defaults: 200 Hz (1 kHz / 5), DLPF_CFG 3 (44/42 Hz), +-500 deg/s, +-4 g, 3 attempts, 10 polls. */
extern const twip_mpu_boot_cfg_t twip_mpu_boot_cfg_default;

/** Result of a start-up. */
typedef struct {
  uint8_t state;        /**< TWIP_BOOT_* */
  uint8_t error;        /**< TWIP_BOOT_ERR_* of the last attempt */
  uint8_t who_am_i;     /**< last WHO_AM_I value read (0 if never read) */
  uint8_t attempts;     /**< attempts used */
  uint8_t failed_reg;   /**< register of the failing access / mismatch */
  int32_t status;       /**< twip_status_t of the boot */
  uint32_t n_writes;    /**< I2C write transactions issued */
  uint32_t n_reads;     /**< I2C read transactions issued */
  uint32_t n_nacks;     /**< transactions that failed */
} twip_mpu_boot_info_t;

/**
 * Run the start-up sequence on board with cfg and fill info.
 * NULL board/cfg/info or NULL I2C functions -> TWIP_ERR_NULL (info untouched
 * unless it is non-NULL, then state FAILED, error CONFIG); an invalid cfg ->
 * TWIP_ERR_RANGE. Dead bus -> TWIP_ERR_NOT_FOUND (error NO_DEVICE); wrong
 * WHO_AM_I -> TWIP_ERR_INVALID (WRONG_ID); reset never clearing or a verify
 * mismatch -> TWIP_ERR_STATE. TWIP_OK with state OK on success.
 */
twip_status_t twip_mpu_boot_run(const twip_board_t *board, const twip_mpu_boot_cfg_t *cfg,
                                twip_mpu_boot_info_t *info);

/** Validate a start-up configuration (TWIP_ERR_NULL / TWIP_ERR_RANGE). */
twip_status_t twip_mpu_boot_cfg_check(const twip_mpu_boot_cfg_t *cfg);

/* ---- gyro calibration --------------------------------------------------- */

/** Calibration states (twip_gyrocal_t.state). */
enum {
  TWIP_CAL_IDLE = 0,    /**< not started */
  TWIP_CAL_RUNNING = 1, /**< collecting a still window */
  TWIP_CAL_DONE = 2,    /**< bias_radps valid */
  TWIP_CAL_FAILED = 3   /**< bias implausible (latched until restarted) */
};

typedef struct {
  uint32_t n_samples;       /**< good samples per window (CAL_TIME_S x rate) */
  float max_spread_radps;   /**< CAL_GYRO_SPREAD: per-axis max-min within a window */
  float max_accel_dev_mps2; /**< CAL_ACC_TOL: ||f| - g| allowed while still */
  float max_bias_radps;     /**< CAL_MAX_BIAS: plausible bias bound per axis */
  float g_mps2;             /**< gravity the |f| check uses */
} twip_gyrocal_cfg_t;

/** Defaults: 200 samples, 0.05 rad/s spread, 1.5 m/s^2, 20 deg/s, 9.81. */
extern const twip_gyrocal_cfg_t twip_gyrocal_cfg_default;

typedef struct {
  twip_gyrocal_cfg_t cfg;
  uint8_t state;            /**< TWIP_CAL_* */
  uint32_t count;           /**< samples in the current window */
  uint32_t restarts;        /**< windows restarted by motion / IMU failure */
  float sum_radps[3];
  float min_radps[3];
  float max_radps[3];
  float bias_radps[3];      /**< result (DONE), or the implausible mean (FAILED) */
  float sum_norm_mps2;      /**< sum of |f| over the current window */
  float accel_norm_mps2;    /**< result (DONE): the mean |f| at rest, this unit's 1 g */
  float sum_accel_mps2[3];  /**< sum of f (body axes) over the current window */
  float accel_mean_mps2[3]; /**< result (DONE): the mean f at rest (the level trim's input) */
} twip_gyrocal_t;

/** Validate cfg, state IDLE. NULL -> TWIP_ERR_NULL, NaN -> TWIP_ERR_NAN,
 *  n_samples 0 or a non-positive limit -> TWIP_ERR_RANGE; ctx untouched on error. */
twip_status_t twip_gyrocal_init(twip_gyrocal_t *ctx, const twip_gyrocal_cfg_t *cfg);

/** Start (or restart) a calibration: state RUNNING, window empty. */
twip_status_t twip_gyrocal_start(twip_gyrocal_t *ctx);

/**
 * Feed one sample (s NULL = the IMU read failed: the window restarts).
 * Only acts while RUNNING. Returns TWIP_OK (also when not running),
 * TWIP_ERR_NULL for a NULL ctx, TWIP_ERR_NAN for a non-finite sample
 * (window restarted).
 */
twip_status_t twip_gyrocal_update(twip_gyrocal_t *ctx, const twip_imu_sample_t *s);

/** Current state (TWIP_CAL_IDLE for NULL). */
uint8_t twip_gyrocal_state(const twip_gyrocal_t *ctx);

#endif /* TWIP_BOARD_H */
