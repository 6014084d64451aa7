/**
 * @file traction.h
 * @brief Traction control: detects a wheel slipping on the floor and backs
 *        its torque off until it grips again (docs/firmware.md, "Traction
 *        control"; the world's wheel-floor contact: docs/model.md section 1.7).
 *
 * A balancing robot cannot stop to look at its wheels: when a torque asks for
 * more than the floor's mu N, the wheel spins up faster than the body can
 * accelerate, the encoders (and the odometry, and the estimate built on it)
 * report a speed the vehicle does not have, and the torque is wasted spinning
 * the wheel. Per tick:
 *
 *   a   = f_x cos(theta) + f_z sin(theta) - h (theta_ddot cos(theta)
 *         - theta_rate^2 sin(theta))                 (the IMU's forward
 *         specific force turned into the axle's horizontal acceleration; h
 *         the IMU's mount height, f the accelerometer in the body frame)
 *   v_g += a dt; while no wheel slips, v_g += dt / tau (v_enc - v_g)
 *         (the ground speed: the IMU's acceleration, held to the encoders'
 *         mean speed v_enc = r (phidot_l + phidot_r) / 2 with time constant
 *         tau while they can be trusted; while one wheel slips, to the other
 *         one's r phidot_j -+ D yaw_rate; while both slip, the IMU alone; an
 *         accelerometer offset or a tilt error eps biases it by b tau or
 *         g eps tau only)
 *   e_i = r (phidot_i - psidot_i)   (wheel i's rim speed against the ground
 *         speed the IMU says its contact has, v_g -+ D yaw_rate: the slip
 *         velocity; psidot_i is that ground speed / r passed through a copy
 *         of the odometry's tracking loop, same alpha and beta, so that both
 *         sides lag alike and a hard acceleration is not taken for a slip)
 *   slip_i: on when |e_i| > slip_on, off when |e_i| < slip_off (hysteresis);
 *   gain_i: while slipping ramps down to gain_min in t_down, else back up to
 *           1 in t_up; the wheel's torque command is multiplied by gain_i.
 *
 * A slip longer than TWIP_TC_MAX_SLIP_S (both wheels, so v_g runs on the
 * IMU alone) resets v_g to v_enc: a stuck detection cannot starve the
 * balance of torque for ever. On a floor that grips (no slip) every e_i stays
 * near 0, every gain at exactly 1 and the torques pass through untouched.
 * Disarmed or out of BALANCE/TRACK/MANUAL the state resets (twip_traction_reset).
 */
#ifndef TWIP_TRACTION_H
#define TWIP_TRACTION_H
#include "twip/common.h"

/** the longest slip of both wheels before v_g is re-seated on the encoders [s] */
#define TWIP_TC_MAX_SLIP_S 0.1f

/** Configuration (parameters TC_*). */
typedef struct {
  uint8_t enable;        /**< TC_ENABLE: 1 on, 0 off (torques pass through; the default) */
  float slip_on_mps;     /**< TC_SLIP_ON: |slip velocity| that starts a slip (0.5 m/s) */
  float slip_off_mps;    /**< TC_SLIP_OFF: ... below which it ends, < slip_on (0.15 m/s) */
  float gain_min;        /**< TC_GAIN_MIN: the torque gain a slip ramps down to (0.6) */
  float t_down_s;        /**< TC_T_DOWN: 1 -> gain_min ramp time (0.04 s) */
  float t_up_s;          /**< TC_T_UP: gain_min -> 1 ramp time (0.05 s) */
  float tau_s;           /**< TC_TAU: ground-speed filter time constant (0.05 s) */
  float wheel_radius_m;  /**< r (derived: ODO_WHEEL_R) */
  float half_track_m;    /**< D (derived: ODO_HALF_TRACK) */
  float mount_height_m;  /**< h of the IMU (derived: ATT_MOUNT_H) */
  float dt_s;            /**< tick (derived) */
} twip_traction_cfg_t;

extern const twip_traction_cfg_t twip_traction_cfg_default;

/** State (caller-owned). */
typedef struct {
  twip_traction_cfg_t cfg;
  bool active;           /**< v_g seeded (first tick after a reset done) */
  float v_g_mps;         /**< ground speed estimate */
  float slip_mps[2];     /**< e_i, left, right */
  float loop_err_rad[2]; /**< the IMU-side tracking loops' phase error (as odometry.h's) */
  float loop_rate_radps[2]; /**< ... and their rate: the IMU's wheel rate, lagged as the encoders' */
  float gain[2];         /**< torque gains, left, right */
  uint8_t slipping[2];   /**< 1 while wheel i slips */
  float slip_time_s;     /**< how long both wheels have slipped */
  uint32_t n_events;     /**< slips detected (a wheel entering slip) */
  uint32_t n_slip_ticks; /**< ticks with a wheel slipping */
} twip_traction_t;

/** Validate cfg (TWIP_ERR_RANGE) and reset. */
twip_status_t twip_traction_init(twip_traction_t *ctx, const twip_traction_cfg_t *cfg);

/** Forget the filter and the slips (gains back to 1); counters kept. */
void twip_traction_reset(twip_traction_t *ctx);

/**
 * One tick: accel_mps2 the accelerometer's specific force (body x, y, z),
 * theta / theta_rate / theta_ddot the attitude, yaw_rate_radps the gyro's,
 * wheel_radps the odometry's absolute wheel rates (left, right), loop_alpha /
 * loop_beta its tracking loop's gains (twip_odometry_t); tau_nm
 * (left, right) the controller's torques, scaled in place by the gains.
 * Returns 1 when a wheel slips this tick, 0 if not, TWIP_ERR_* on a NULL or
 * non-finite input (torques untouched).
 */
int twip_traction_update(twip_traction_t *ctx, const float accel_mps2[3], float theta_rad,
                         float theta_rate_radps, float theta_ddot_radps2, float yaw_rate_radps,
                         const float wheel_radps[2], float loop_alpha, float loop_beta,
                         float tau_nm[2]);

#endif /* TWIP_TRACTION_H */
