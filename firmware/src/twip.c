/**
 * @file twip.c
 * @brief The firmware's top level: configuration, parameter table, mode
 *        machine and the fixed-rate step. See twip.h.
 */
#include "twip/twip.h"
#include "common_priv.h"

#include "link_priv.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

/* ---- module groups re-initialised by a parameter write -------------------- */
#define G_IMU 0x01u
#define G_ATT 0x02u
#define G_ODO 0x04u
#define G_UWB 0x08u
#define G_EST 0x10u
#define G_TRAJ 0x20u
#define G_CTRL 0x40u
#define G_CAL 0x80u
/* the motor drive (motor.h) */
#define G_MOT 0x200u
#define G_ALL (0xFFu | G_MOT)
/* not a module: the MPU-6050's start-up registers (a boot no longer matches) */
#define G_BOOT 0x100u
/* not a module: the entry may be written while armed (see twip.h) */
#define P_ARMED ((uint16_t)TWIP_PARAM_ARMED_OK)

#define OFF(field) ((uint16_t)offsetof(twip_cfg_t, field))
#define FSIZE(field) sizeof(((twip_cfg_t *)0)->field)
/* unsigned integer / enum fields: the descriptor type follows the field's size */
#define UTYPE(field)                                                          \
  ((uint8_t)(FSIZE(field) == 1u ? TWIP_PARAM_U8                               \
                                : (FSIZE(field) == 2u ? TWIP_PARAM_U16 : TWIP_PARAM_U32)))
/* The one-line descriptions are for the host (pytwip's parameter table); no
 * link message carries them. TWIP_PARAM_DOCS=0 (the CMake option, OFF in the
 * Cortex-M4F image: docs/target.md) leaves the strings out: desc is then ""
 * for every entry, and the table is otherwise the same. */
#ifndef TWIP_PARAM_DOCS
#define TWIP_PARAM_DOCS 1
#endif
#if TWIP_PARAM_DOCS
#define PDOC(d) d
#else
#define PDOC(d) ""
#endif
#define PF(n, field, g, lo, hi, u, d) {n, TWIP_PARAM_F32, OFF(field), g, lo, hi, u, PDOC(d)}
#define PU(n, field, g, lo, hi, u, d) {n, UTYPE(field), OFF(field), g, lo, hi, u, PDOC(d)}
#define PI8(n, field, g, lo, hi, u, d) {n, TWIP_PARAM_I8, OFF(field), g, lo, hi, u, PDOC(d)}

static const twip_param_desc_t k_params[] = {
  PF("SYS_RATE_HZ", rate_hz, G_ALL, 100.0f, 1000.0f, "Hz", "control rate; sets every module's period"),
  PF("SAFE_TIP_RAD", tip_angle_rad, 0, 0.1f, 1.5f, "rad", "tilt beyond which BALANCE/TRACK cut to IDLE (latched)"),
  PF("SAFE_ARM_TILT", arm_max_tilt_rad, 0, 0.0f, 1.0f, "rad", "arming refused while |tilt| exceeds this"),
  PU("SAFE_IMU_FAULT_N", imu_fault_ticks, 0, 0.0f, 1000.0f, "ticks", "consecutive IMU failures tolerated before disarm"),
  PU("SAFE_TICK_GAP", tick_gap, 0, 1.0f, 50.0f, "ticks", "most board ticks one step may advance (missed ticks, integrated); beyond: a tick fault"),
  PF("SAFE_TICK_STALL", tick_stall_s, 0, 0.01f, 5.0f, "s", "a board tick counter stalled longer than this is a tick fault"),
  PF("EST_YAW0", yaw0_rad, G_EST, -3.2f, 3.2f, "rad", "heading the vehicle is placed at"),
  PF("EST_TAG_H", tag_height_m, G_EST, 0.0f, 2.0f, "m", "UWB tag height above the axle along body z"),
  PF("EST_YAW0_SIG", est.yaw0_sigma_rad, G_EST, 0.001f, 4.0f, "rad", "standard deviation of the EST_YAW0 heading prior"),
  PF("EST_POS0_SIG", est.pos0_sigma_m, G_EST, 0.001f, 10.0f, "m", "standard deviation of a position snapped from a UWB fix"),
  PF("EST_Q_V", est.q_v_mps, G_EST, 0.0f, 10.0f, "m/s/rtHz", "EKF odometry speed noise density"),
  PF("EST_Q_W", est.q_w_radps, G_EST, 0.0f, 10.0f, "rad/s/rtHz", "EKF yaw-rate noise density"),
  PF("EST_Q_P", est.q_p_m, G_EST, 0.0f, 10.0f, "m/rts", "EKF position random walk (wheel slip)"),
  PF("EST_VSCL_SIG", est.kv0_sigma, G_EST, 0.0f, 0.5f, "", "EKF speed-scale (wheel radius) prior standard deviation (0: no speed-scale state)"),
  PF("EST_GSCL_SIG", est.kw0_sigma, G_EST, 0.0f, 0.5f, "", "EKF gyro yaw-rate scale prior standard deviation (0: no gyro-scale state)"),
  PF("EST_VSCL_NSE", est.q_kv_rts, G_EST, 0.0f, 0.1f, "1/rts", "EKF speed-scale random walk"),
  PF("EST_GSCL_NSE", est.q_kw_rts, G_EST, 0.0f, 0.1f, "1/rts", "EKF gyro yaw-rate scale random walk"),
  PF("EST_UWB_SIG", est.uwb_sigma_m, G_EST, 0.001f, 10.0f, "m", "EKF UWB range noise standard deviation"),
  PF("EST_UWB_GATE", est.gate_nis, G_EST, 0.1f, 1000.0f, "", "chi^2 (1 dof) gate on a range's normalised innovation squared"),
  PU("EST_QUAR_N", est.quarantine_n, G_EST, 0.0f, 1000.0f, "ranges", "after a gated range, the anchor's next N ranges must pass EST_QUAR_GATE (0 off)"),
  PF("EST_QUAR_GATE", est.quarantine_nis, G_EST, 0.1f, 1000.0f, "", "tighter NIS gate of an anchor in NLOS quarantine (<= EST_UWB_GATE)"),
  PU("EST_UWB_REACQ", est.uwb_reacquire_n, G_EST, 1.0f, 1000.0f, "ranges", "consecutive gated ranges (all anchors) before re-snapping to a UWB fix"),
  PU("EST_INIT_FIXES", est.init_fixes, G_EST, 1.0f, 100.0f, "fixes", "agreeing UWB fixes before the position is (re)initialised (1: the first fix)"),
  PF("EST_INIT_TOL", est.init_tol_m, G_EST, 0.01f, 10.0f, "m", "a UWB fix agrees with the start-up candidate within this distance"),
  PF("EST_FIX_GATE", est.fix_gate_m, G_EST, 0.1f, 100.0f, "m", "a UWB fix further than this from the running estimate disagrees with it"),
  PU("EST_FIX_LOST_N", est.fix_lost_n, G_EST, 0.0f, 1000.0f, "fixes", "disagreeing UWB fixes in a row before the estimate is lost and re-acquired (0 off)"),
  PU("IMU_GYRO_FS", imu.gyro_fs_sel, G_IMU | G_BOOT, 0.0f, 3.0f, "", "MPU-6050 FS_SEL: 0..3 = 250/500/1000/2000 deg/s"),
  PU("IMU_ACC_FS", imu.accel_fs_sel, G_IMU | G_BOOT, 0.0f, 3.0f, "", "MPU-6050 AFS_SEL: 0..3 = 2/4/8/16 g"),
  PU("IMU_DLPF", boot.dlpf_cfg, G_BOOT, 0.0f, 6.0f, "", "MPU-6050 CONFIG DLPF_CFG written at start-up (3: 44 Hz)"),
  PU("IMU_SMPLRT_DIV", boot.smplrt_div, G_BOOT, 0.0f, 255.0f, "", "MPU-6050 SMPLRT_DIV written at start-up"),
  PU("IMU_BOOT_REQ", imu_boot_req, 0, 0.0f, 1.0f, "", "1: arming needs the IMU start-up and gyro calibration"),
  PF("CAL_TIME_S", cal_time_s, G_CAL, 0.05f, 30.0f, "s", "still time averaged by the gyro calibration"),
  PF("CAL_GYRO_SPREAD", cal.max_spread_radps, G_CAL, 0.001f, 1.0f, "rad/s", "calibration restarts when a gyro axis spreads more"),
  PF("CAL_ACC_TOL", cal.max_accel_dev_mps2, G_CAL, 0.01f, 5.0f, "m/s^2", "calibration restarts when ||f|-g| exceeds this"),
  PF("CAL_MAX_BIAS", cal.max_bias_radps, G_CAL, 0.001f, 1.0f, "rad/s", "a gyro bias beyond this fails the calibration"),
  PI8("IMU_MAP_X", imu.axis_map[0], G_IMU, 0.0f, 2.0f, "", "sensor axis that is body x"),
  PI8("IMU_MAP_Y", imu.axis_map[1], G_IMU, 0.0f, 2.0f, "", "sensor axis that is body y"),
  PI8("IMU_MAP_Z", imu.axis_map[2], G_IMU, 0.0f, 2.0f, "", "sensor axis that is body z"),
  PI8("IMU_SIGN_X", imu.axis_sign[0], G_IMU, -1.0f, 1.0f, "", "sign of body x (+1/-1)"),
  PI8("IMU_SIGN_Y", imu.axis_sign[1], G_IMU, -1.0f, 1.0f, "", "sign of body y (+1/-1)"),
  PI8("IMU_SIGN_Z", imu.axis_sign[2], G_IMU, -1.0f, 1.0f, "", "sign of body z (+1/-1)"),
  PF("ATT_TAU_S", att.tau_s, G_ATT, 0.01f, 10.0f, "s", "complementary filter time constant"),
  PF("ATT_ACC_GATE", att.accel_gate, G_ATT, 0.01f, 1.0f, "", "accelerometer used while ||f|/g-1| below this"),
  PF("ATT_MOUNT_H", att.mount_height_m, G_ATT, -1.0f, 1.0f, "m", "IMU height above the axle along body z"),
  PF("ATT_G", att.g_mps2, G_ATT, 9.0f, 10.5f, "m/s^2", "gravity used by the attitude filter"),
  PF("ATT_BIAS_TAU", att.bias_tau_s, G_ATT, 0.0f, 1000.0f, "s", "online pitch-rate bias estimate's time constant (0: off; else >= 1)"),
  PF("ATT_TRIM_Y", att.trim_y_rad, G_ATT, -0.1745f, 0.1745f, "rad", "level trim: accelerometer tilt with the body level (as AHRS_TRIM_Y)"),
  PU("ATT_TRIM_CAL", att_trim_cal, G_CAL, 0.0f, 1.0f, "", "1: the gyro calibration also sets ATT_TRIM_Y (held still at ATT_CAL_TILT)"),
  PF("ATT_CAL_TILT", att_cal_tilt_rad, G_CAL, -0.5f, 0.5f, "rad", "the stand's tilt during the level calibration (0: level)"),
  PU("ODO_CPR", odo.counts_per_rev, G_ODO, 1.0f, 65535.0f, "counts", "encoder counts per wheel revolution"),
  PF("ODO_WHEEL_R", odo.wheel_radius_m, G_ODO, 0.005f, 1.0f, "m", "wheel radius"),
  PF("ODO_HALF_TRACK", odo.half_track_m, G_ODO, 0.01f, 5.0f, "m", "half the distance between the wheels"),
  PI8("ODO_SIGN_L", odo.sign_left, G_ODO, -1.0f, 1.0f, "", "left encoder direction (+1/-1)"),
  PI8("ODO_SIGN_R", odo.sign_right, G_ODO, -1.0f, 1.0f, "", "right encoder direction (+1/-1)"),
  PF("ODO_MAX_WSPD", odo.max_wheel_speed_radps, G_ODO, 1.0f, 1000.0f, "rad/s", "wheel rate beyond which a count step is a glitch"),
  PF("ODO_VEL_BW", odo.vel_bandwidth_hz, G_ODO, 0.5f, 150.0f, "Hz", "velocity tracking-loop natural frequency"),
  PF("ODO_VEL_ZETA", odo.vel_damping, G_ODO, 0.3f, 3.0f, "", "velocity tracking-loop damping"),
  PF("ODO_ACC_TAU", odo.accel_tau_s, G_ODO, 0.0f, 1.0f, "s", "low-pass time constant of dv/dt"),
  PF("UWB_A0_X", uwb.anchor_m[0][0], G_UWB | G_EST, -1000.0f, 1000.0f, "m", "anchor 0 X"),
  PF("UWB_A0_Y", uwb.anchor_m[0][1], G_UWB | G_EST, -1000.0f, 1000.0f, "m", "anchor 0 Y"),
  PF("UWB_A0_Z", uwb.anchor_m[0][2], G_UWB | G_EST, -1000.0f, 1000.0f, "m", "anchor 0 Z"),
  PF("UWB_A1_X", uwb.anchor_m[1][0], G_UWB | G_EST, -1000.0f, 1000.0f, "m", "anchor 1 X"),
  PF("UWB_A1_Y", uwb.anchor_m[1][1], G_UWB | G_EST, -1000.0f, 1000.0f, "m", "anchor 1 Y"),
  PF("UWB_A1_Z", uwb.anchor_m[1][2], G_UWB | G_EST, -1000.0f, 1000.0f, "m", "anchor 1 Z"),
  PF("UWB_A2_X", uwb.anchor_m[2][0], G_UWB | G_EST, -1000.0f, 1000.0f, "m", "anchor 2 X"),
  PF("UWB_A2_Y", uwb.anchor_m[2][1], G_UWB | G_EST, -1000.0f, 1000.0f, "m", "anchor 2 Y"),
  PF("UWB_A2_Z", uwb.anchor_m[2][2], G_UWB | G_EST, -1000.0f, 1000.0f, "m", "anchor 2 Z"),
  PF("UWB_A3_X", uwb.anchor_m[3][0], G_UWB | G_EST, -1000.0f, 1000.0f, "m", "anchor 3 X"),
  PF("UWB_A3_Y", uwb.anchor_m[3][1], G_UWB | G_EST, -1000.0f, 1000.0f, "m", "anchor 3 Y"),
  PF("UWB_A3_Z", uwb.anchor_m[3][2], G_UWB | G_EST, -1000.0f, 1000.0f, "m", "anchor 3 Z"),
  PU("UWB_HGT_MODE", uwb.height_mode, G_UWB, 0.0f, 2.0f, "", "0 known tag height (2-D), 1 auto, 2 free: 3-D solve"),
  PF("UWB_COPLANAR", uwb.coplanar_tol_m, G_UWB, 0.0f, 10.0f, "m", "anchor coplanarity tolerance"),
  PF("UWB_MIN_RANGE", uwb.min_range_m, G_UWB, 0.0f, 1000.0f, "m", "shortest accepted range"),
  PF("UWB_MAX_RANGE", uwb.max_range_m, G_UWB, 0.0f, 1000.0f, "m", "longest accepted range"),
  PU("UWB_GN_ITERS", uwb.gn_iters, G_UWB, 0.0f, 20.0f, "", "Gauss-Newton refinement steps"),
  PF("UWB_MAX_RESID", uwb.max_residual_m, G_UWB, 0.001f, 100.0f, "m", "RMS residual limit of a valid fix"),
  PF("SAFE_STOP_DECEL", stop_decel_mps2, 0, 0.05f, 10.0f, "m/s^2", "BALANCE from motion: v_d ramps to 0 at this rate"),
  PF("SAFE_STOP_WDEC", stop_wdecel_radps2, 0, 0.1f, 50.0f, "rad/s^2", "BALANCE from motion: w_d ramps to 0 at this rate"),
  PF("UWB_MAX_AGE_S", uwb_max_age_s, G_UWB, 0.01f, 10.0f, "s", "staleness limit of a stored range"),
  PU("UWB_CAL_EN", uwb_cal_en, G_UWB, 0.0f, 1.0f, "", "1: measure per-anchor range offsets while held at the stand"),
  PF("UWB_CAL_X", uwb_cal_x_m, G_UWB, -1000.0f, 1000.0f, "m", "surveyed stand position X (range-offset calibration)"),
  PF("UWB_CAL_Y", uwb_cal_y_m, G_UWB, -1000.0f, 1000.0f, "m", "surveyed stand position Y (range-offset calibration)"),
  PU("UWB_CAL_N", uwb_cal_n_min, G_UWB, 0.0f, 10000.0f, "ranges", "ranges per anchor the stand calibration averages before arming is allowed (0: no minimum)"),
  PF("UWB_CAL_GATE", uwb_cal_gate_m, G_UWB, 0.01f, 5.0f, "m", "ranges further than this from the expected one are not averaged"),
  PF("UWB_MIN_DET", uwb.min_rel_det, G_UWB, 1.0e-09f, 0.1f, "", "conditioning limit of the solver"),
  PU("TRAJ_TYPE", traj.type, G_TRAJ, 0.0f, 3.0f, "", "0 circle, 1 trifolium, 2 hexagon, 3 the loaded path (twip_path_load)"),
  PF("TRAJ_CIRC_R", traj.circle_radius_m, G_TRAJ, 0.01f, 1000.0f, "m", "circle radius"),
  PF("TRAJ_CIRC_V", traj.circle_speed_mps, G_TRAJ, 0.01f, 10.0f, "m/s", "circle speed"),
  PF("TRAJ_TRI_RHO", traj.trifolium_rho_m, G_TRAJ, 0.01f, 1000.0f, "m", "trifolium size rho"),
  PF("TRAJ_TRI_C", traj.trifolium_c_radps, G_TRAJ, 0.001f, 10.0f, "rad/s", "trifolium rate c"),
  PF("TRAJ_HEX_R", traj.hexagon_radius_m, G_TRAJ, 0.01f, 1000.0f, "m", "hexagon circumradius"),
  PF("TRAJ_HEX_V", traj.hexagon_speed_mps, G_TRAJ, 0.01f, 10.0f, "m/s", "hexagon speed"),
  /* the feasible reference (trajectory.h, docs/model.md section 3.7) */
  PU("REF_MODE", traj.ref_mode, G_TRAJ, 0.0f, 1.0f, "", "reference: 0 raw (the paper's), 1 feasible (the REF_* limits from rest)"),
  PU("REF_HEX_CORNER", traj.hex_corner, G_TRAJ, 0.0f, 1.0f, "", "feasible hexagon at a vertex: 0 stop and turn in place, 1 round the corner"),
  PF("REF_VMAX", traj.ref_vmax_mps, G_TRAJ, 0.01f, 10.0f, "m/s", "feasible reference: speed limit"),
  PF("REF_AMAX", traj.ref_amax_mps2, G_TRAJ, 0.01f, 20.0f, "m/s^2", "feasible reference: acceleration limit"),
  PF("REF_WMAX", traj.ref_wmax_radps, G_TRAJ, 0.01f, 20.0f, "rad/s", "feasible reference: yaw-rate limit"),
  PF("REF_WDMAX", traj.ref_wdmax_radps2, G_TRAJ, 0.01f, 100.0f, "rad/s^2", "feasible reference: yaw-acceleration limit"),
  PF("REF_LEAN_MAX", traj.ref_lean_max_rad, G_TRAJ, 0.001f, 1.2f, "rad", "feasible reference: quasi-static lean atan(a/g) limit"),
  PF("REF_ALAT_MAX", traj.ref_alat_max_mps2, G_TRAJ, 0.01f, 20.0f, "m/s^2", "feasible reference: centripetal acceleration v w limit"),
  PF("REF_START_S", traj.ref_start_s, G_TRAJ, 0.0f, 30.0f, "s", "feasible reference: wait at the start point, at rest, after the release"),
  PU("CTRL_INNER", ctrl.inner, G_CTRL, 0.0f, 2.0f, "", "inner loop: 0 P (PID), 1 S (SMC), 2 2S (2-RASMC)"),
  PU("CTRL_OUTER", ctrl.outer, G_CTRL, 0.0f, 1.0f, "", "outer loop: 0 D (Lyapunov), 1 B (backstepping)"),
  PF("CTRL_L1", ctrl.lambda1, G_CTRL, 0.0f, 100.0f, "", "outer-loop gain lambda1"),
  PF("CTRL_L2", ctrl.lambda2, G_CTRL, 0.01f, 100.0f, "1/s", "outer-loop gain lambda2"),
  PF("CTRL_L3", ctrl.lambda3, G_CTRL, 0.01f, 1000.0f, "1/m^2", "outer-loop gain lambda3"),
  PF("CTRL_L4", ctrl.lambda4, G_CTRL, 0.01f, 100.0f, "rad/s", "outer-loop gain lambda4"),
  PF("CTRL_C1", ctrl.c1, G_CTRL, 0.01f, 1000.0f, "1/s", "s1 heading gain c1"),
  PF("CTRL_C2", ctrl.c2, G_CTRL, 0.01f, 1000.0f, "1/s", "s2 speed-integral gain c2"),
  PF("CTRL_C3", ctrl.c3, G_CTRL, 0.01f, 1000.0f, "1/s", "s2 tilt gain c3"),
  PF("CTRL_C4", ctrl.c4, G_CTRL, -1000.0f, -0.001f, "rad/m", "s2 speed weight c4 (negative: c4 > 0 is unstable)"),
  PF("CTRL_TAU_MAX", ctrl.tau_wheel_max_nm, G_CTRL, 0.01f, 100.0f, "N.m", "per-wheel torque limit"),
  PF("CTRL_VFILT_HZ", ctrl.v_filter_hz, G_CTRL, 0.1f, 15.0f, "Hz", "bandwidth of the v_d command prefilter"),
  PF("CTRL_WFILT_HZ", ctrl.w_filter_hz, G_CTRL, 0.1f, 15.0f, "Hz", "bandwidth of the w_d command prefilter"),
  PF("CTRL_B_WEY", ctrl.b_w_ey_gain, G_CTRL, 0.0f, 1.0f, "", "weight of the derived w*e_y term of the B law (0 = 3p form)"),
  PF("CTRL_VD_MAX", ctrl.v_d_max_mps, G_CTRL, 0.01f, 10.0f, "m/s", "clamp of the outer loop's |v_d|"),
  PF("CTRL_WD_MAX", ctrl.w_d_max_radps, G_CTRL, 0.01f, 50.0f, "rad/s", "clamp of the outer loop's |w_d|"),
  PF("CTRL_LEAN_MAX", ctrl.theta_cmd_max_rad, G_CTRL, 0.01f, 1.0f, "rad", "lean limit of the speed part of s2"),
  PF("CTRL_ES_MAX", ctrl.e_s_max_m, G_CTRL, 0.001f, 1000.0f, "m", "bound of the speed-error integral"),
  PF("CTRL_EPSI_MAX", ctrl.e_psi_max_rad, G_CTRL, 0.001f, 1000.0f, "rad", "bound of the yaw-rate-error integral"),
  PF("STW_K1_INIT", ctrl.sta_w.k1_init, G_CTRL, 0.0f, 10000.0f, "", "yaw STA initial k1"),
  PF("STW_K1_MIN", ctrl.sta_w.k1_min, G_CTRL, 0.0f, 10000.0f, "", "yaw STA lower bound of k1"),
  PF("STW_K1_MAX", ctrl.sta_w.k1_max, G_CTRL, 0.0f, 10000.0f, "", "yaw STA upper bound of k1"),
  PF("STW_K2", ctrl.sta_w.k2, G_CTRL, 0.0f, 10000.0f, "1/s", "yaw STA linear gain k2"),
  PF("STW_K4", ctrl.sta_w.k4, G_CTRL, 0.0f, 1000000.0f, "1/s^2", "yaw STA linear integral gain k4"),
  PF("STW_VARPI", ctrl.sta_w.varpi, G_CTRL, 0.0f, 10000.0f, "", "yaw STA adaptation rate varpi"),
  PF("STW_GAMMA", ctrl.sta_w.gamma, G_CTRL, 0.0f, 10000.0f, "", "yaw STA adaptation gamma"),
  PF("STW_MU", ctrl.sta_w.mu, G_CTRL, 0.0f, 1000.0f, "", "yaw STA adaptation boundary mu"),
  PF("STW_EPS", ctrl.sta_w.eps, G_CTRL, 0.0f, 1000.0f, "", "yaw STA k3 = 2 eps k1"),
  PF("STW_ETA", ctrl.sta_w.eta, G_CTRL, 0.0f, 10000.0f, "", "yaw STA k1 growth at k1_min"),
  PF("STW_ZMAX", ctrl.sta_w.z_max, G_CTRL, 0.001f, 1000000.0f, "", "yaw STA bound of the STA integrator"),
  PF("STV_K1_INIT", ctrl.sta_v.k1_init, G_CTRL, 0.0f, 10000.0f, "", "speed-tilt STA initial k1"),
  PF("STV_K1_MIN", ctrl.sta_v.k1_min, G_CTRL, 0.0f, 10000.0f, "", "speed-tilt STA lower bound of k1"),
  PF("STV_K1_MAX", ctrl.sta_v.k1_max, G_CTRL, 0.0f, 10000.0f, "", "speed-tilt STA upper bound of k1"),
  PF("STV_K2", ctrl.sta_v.k2, G_CTRL, 0.0f, 10000.0f, "1/s", "speed-tilt STA linear gain k2"),
  PF("STV_K4", ctrl.sta_v.k4, G_CTRL, 0.0f, 1000000.0f, "1/s^2", "speed-tilt STA linear integral gain k4"),
  PF("STV_VARPI", ctrl.sta_v.varpi, G_CTRL, 0.0f, 10000.0f, "", "speed-tilt STA adaptation rate varpi"),
  PF("STV_GAMMA", ctrl.sta_v.gamma, G_CTRL, 0.0f, 10000.0f, "", "speed-tilt STA adaptation gamma"),
  PF("STV_MU", ctrl.sta_v.mu, G_CTRL, 0.0f, 1000.0f, "", "speed-tilt STA adaptation boundary mu"),
  PF("STV_EPS", ctrl.sta_v.eps, G_CTRL, 0.0f, 1000.0f, "", "speed-tilt STA k3 = 2 eps k1"),
  PF("STV_ETA", ctrl.sta_v.eta, G_CTRL, 0.0f, 10000.0f, "", "speed-tilt STA k1 growth at k1_min"),
  PF("STV_ZMAX", ctrl.sta_v.z_max, G_CTRL, 0.001f, 1000000.0f, "", "speed-tilt STA bound of the STA integrator"),
  PU("CTRL_OUTER_AW", ctrl.outer_aw, G_CTRL, 0.0f, 1.0f, "", "outer-loop anti-windup: 1 hold the command prefilters while the torque clamps"),
  PF("CTRL_S_K1", ctrl.s_k1_radps2, G_CTRL, 0.001f, 10000.0f, "rad/s^2", "inner S: yaw reaching gain K1"),
  PF("CTRL_S_K2", ctrl.s_k2_radps2, G_CTRL, 0.001f, 10000.0f, "rad/s^2", "inner S: speed-tilt reaching gain K2"),
  PF("CTRL_S_PHI1", ctrl.s_phi1_radps, G_CTRL, 0.001f, 100.0f, "rad/s", "inner S: boundary-layer width of s1"),
  PF("CTRL_S_PHI2", ctrl.s_phi2_radps, G_CTRL, 0.001f, 100.0f, "rad/s", "inner S: boundary-layer width of s2"),
  PF("CTRL_P_KP", ctrl.p_kp_nm_per_rad, G_CTRL, 0.001f, 100.0f, "N.m/rad", "inner P: tilt proportional gain"),
  PF("CTRL_P_KI", ctrl.p_ki_nm_per_rads, G_CTRL, 0.0f, 1000.0f, "N.m/(rad.s)", "inner P: tilt integral gain"),
  PF("CTRL_P_KD", ctrl.p_kd_nms_per_rad, G_CTRL, 0.0f, 100.0f, "N.m.s/rad", "inner P: tilt derivative gain (on the measured tilt rate)"),
  PF("CTRL_P_VKP", ctrl.p_vkp_rad_per_mps, G_CTRL, 0.0f, 10.0f, "rad/(m/s)", "inner P: speed PI proportional gain (lean command)"),
  PF("CTRL_P_VKI", ctrl.p_vki_rad_per_m, G_CTRL, 0.0f, 100.0f, "rad/m", "inner P: speed PI integral gain (lean command)"),
  PF("CTRL_P_WKP", ctrl.p_wkp_nms_per_rad, G_CTRL, 0.0f, 100.0f, "N.m.s/rad", "inner P: yaw-rate proportional gain"),
  PF("CTRL_P_WKI", ctrl.p_wki_nm_per_rad, G_CTRL, 0.0f, 1000.0f, "N.m/rad", "inner P: yaw-rate integral gain"),
  PF("CTRL_P_WKD", ctrl.p_wkd_nms2_per_rad, G_CTRL, 0.0f, 10.0f, "N.m.s^2/rad", "inner P: yaw-rate derivative gain (on the measured yaw rate)"),
  PF("CTRL_P_I_MAX", ctrl.p_i_max_nm, G_CTRL, 0.001f, 100.0f, "N.m", "inner P: bound of the tilt and yaw I terms"),
  PF("CTRL_D_L2", ctrl.d_lambda2, G_CTRL, 0.01f, 100.0f, "1/s", "outer D: its own lambda2 (e_x gain)"),
  PF("CTRL_D_L3", ctrl.d_lambda3, G_CTRL, 0.01f, 1000.0f, "1/m^2", "outer D: its own lambda3 (e_y gain of the yaw law)"),
  PF("CTRL_D_L4", ctrl.d_lambda4, G_CTRL, 0.01f, 100.0f, "rad/s", "outer D: its own lambda4 (heading gain)"),
  PF("MDL_M", ctrl.plant.m_kg, G_CTRL, 0.01f, 100.0f, "kg", "controller model: body mass m"),
  PF("MDL_MW", ctrl.plant.mw_kg, G_CTRL, 0.001f, 10.0f, "kg", "controller model: wheel mass M_w"),
  PF("MDL_R", ctrl.plant.r_m, G_CTRL | G_EST, 0.005f, 1.0f, "m", "controller model: wheel radius r"),
  PF("MDL_L", ctrl.plant.l_m, G_CTRL, 0.005f, 2.0f, "m", "controller model: axle to body CoM l"),
  PF("MDL_JW", ctrl.plant.jw_kgm2, G_CTRL, 1.0e-07f, 1.0f, "kg.m^2", "controller model: wheel inertia J_w"),
  PF("MDL_JTHETA", ctrl.plant.jtheta_kgm2, G_CTRL, 1.0e-06f, 10.0f, "kg.m^2", "controller model: body pitch inertia J_theta"),
  PF("MDL_JDELTA", ctrl.plant.jdelta_kgm2, G_CTRL, 1.0e-06f, 10.0f, "kg.m^2", "controller model: body yaw inertia J_delta"),
  PF("MDL_D", ctrl.plant.d_m, G_CTRL, 0.01f, 5.0f, "m", "controller model: half wheel distance D"),
  PF("MDL_G", ctrl.plant.g_mps2, G_CTRL, 9.0f, 10.5f, "m/s^2", "controller model: gravity g"),
  PF("MDL_JM", ctrl.plant.jm_kgm2, G_CTRL, 0.0f, 1.0f, "kg.m^2", "controller model: each gearmotor's rotor at the wheel, J_rotor N^2 (0: none)"),
  /* the command link (docs/link.md); P_ARMED: may change while armed */
  PU("LINK_RX_BUDGET", link.rx_budget, 0, 16.0f, 2048.0f, "bytes", "link bytes parsed per tick at most"),
  PU("LINK_RX_FRAMES", link.rx_frames_max, 0, 1.0f, 32.0f, "frames", "link frames finished (acted on) per tick at most"),
  PU("LINK_SIG_BLOCKS", link.sig_blocks, 0, 1.0f, 16.0f, "blocks", "SHA-256 blocks per tick for signing/checking (keyed)"),
  PU("LINK_TS_AHEAD", link.sign_ahead_s, 0, 1.0f, 86400.0f, "s", "keyed: refuse a signed frame this far ahead of our timestamp (once synchronised)"),
  PF("LINK_PARAM_HZ", link.param_hz, P_ARMED, 1.0f, 200.0f, "Hz", "PARAM_VALUE rate answering PARAM_REQUEST_LIST"),
  PF("TEL_ATT_HZ", link.tel_att_hz, P_ARMED, 0.0f, 50.0f, "Hz", "ATTITUDE telemetry rate (0 off)"),
  PF("TEL_POS_HZ", link.tel_pos_hz, P_ARMED, 0.0f, 50.0f, "Hz", "LOCAL_POSITION_NED telemetry rate (0 off)"),
  PF("TEL_SYS_HZ", link.tel_sys_hz, P_ARMED, 0.0f, 10.0f, "Hz", "SYS_STATUS telemetry rate (0 off)"),
  PF("TEL_TRK_HZ", link.tel_trk_hz, P_ARMED, 0.0f, 50.0f, "Hz", "TWIP_TRACKING telemetry rate (0 off)"),
  PF("FS_GCS_HOLD_S", link.fs_hold_s, P_ARMED, 0.5f, 60.0f, "s", "GCS heartbeat loss: TRACK/MANUAL to BALANCE after"),
  PF("FS_GCS_STOP_S", link.fs_stop_s, P_ARMED, 1.0f, 600.0f, "s", "GCS heartbeat loss: latched controlled stop after"),
  PF("MAN_V_MAX", link.man_v_max_mps, 0, 0.0f, 2.0f, "m/s", "MANUAL: forward speed at joystick x = 1000"),
  PF("MAN_W_MAX", link.man_w_max_radps, 0, 0.0f, 6.0f, "rad/s", "MANUAL: yaw rate at joystick r = 1000 (CCW)"),
  PF("MAN_TIMEOUT_S", link.man_timeout_s, 0, 0.05f, 5.0f, "s", "MANUAL: joystick older than this gives zero speed"),
  /* the supervisor's battery and motor-overcurrent protection (supervisor.h) */
  PF("BATT_LOW_VOLT", sup.batt_low_v, 0, 0.0f, 60.0f, "V", "battery LOW stage below this filtered voltage (0 off)"),
  PF("BATT_CRT_VOLT", sup.batt_crt_v, 0, 0.0f, 60.0f, "V", "battery CRITICAL stage below this filtered voltage (0 off)"),
  PF("BATT_LOW_TIMER", sup.batt_low_timer_s, 0, 0.0f, 120.0f, "s", "time below a battery threshold before its stage rises"),
  PF("BATT_FILT_TAU", sup.batt_filt_tau_s, 0, 0.0f, 60.0f, "s", "time constant of the battery-voltage low-pass"),
  PU("BATT_FS_LOW_ACT", sup.batt_fs_low_act, 0, 0.0f, 2.0f, "", "battery LOW action: 0 report, 1 hold (stop in place), 2 brake and disarm"),
  PU("BATT_FS_CRT_ACT", sup.batt_fs_crt_act, 0, 0.0f, 2.0f, "", "battery CRITICAL action: 0 report, 1 hold (stop in place), 2 brake and disarm"),
  PF("SAFE_OC_A", sup.oc_limit_a, 0, 0.0f, 100.0f, "A", "motor overcurrent: per-wheel |current| limit (0 off)"),
  PF("SAFE_OC_TIME", sup.oc_time_s, 0, 0.0f, 60.0f, "s", "motor overcurrent: time above SAFE_OC_A before brake and disarm"),
  PF("SAFE_STOPPED_V", sup.stopped_v_mps, 0, 0.0f, 2.0f, "m/s", "brake-and-disarm: disarm once |v| is below this with the ramp at zero"),
  PF("SAFE_BRAKE_TMO", sup.brake_timeout_s, 0, 0.0f, 60.0f, "s", "brake-and-disarm: disarm at the latest this long after the ramp reached zero"),
  /* traction control (traction.h) */
  PU("TC_ENABLE", tc.enable, G_CTRL, 0.0f, 1.0f, "", "traction control: 1 on (back a slipping wheel's torque off), 0 off"),
  PF("TC_SLIP_ON", tc.slip_on_mps, G_CTRL, 0.01f, 5.0f, "m/s", "traction control: |rim - ground speed| that starts a slip"),
  PF("TC_SLIP_OFF", tc.slip_off_mps, G_CTRL, 0.005f, 5.0f, "m/s", "traction control: ... below which the slip ends (< TC_SLIP_ON)"),
  PF("TC_GAIN_MIN", tc.gain_min, G_CTRL, 0.0f, 0.99f, "", "traction control: torque gain a slip ramps down to"),
  PF("TC_T_DOWN", tc.t_down_s, G_CTRL, 0.001f, 2.0f, "s", "traction control: ramp time 1 -> TC_GAIN_MIN while slipping"),
  PF("TC_T_UP", tc.t_up_s, G_CTRL, 0.001f, 10.0f, "s", "traction control: ramp time TC_GAIN_MIN -> 1 after a slip"),
  PF("TC_TAU", tc.tau_s, G_CTRL, 0.005f, 10.0f, "s", "traction control: ground-speed filter time constant (IMU held to the encoders)"),
  /* push recovery in TRACK (recovery.h) */
  PU("RCV_ENABLE", rcv.enable, G_CTRL, 0.0f, 1.0f, "", "push recovery: 1 on (balance first after a large disturbance, then rejoin the path), 0 off"),
  PF("RCV_TILT", rcv.tilt_on_rad, G_CTRL, 0.05f, 1.5f, "rad", "push recovery: |tilt| that starts a recovery"),
  PF("RCV_RATE", rcv.rate_on_radps, G_CTRL, 0.1f, 50.0f, "rad/s", "push recovery: |tilt rate| that starts a recovery"),
  PF("RCV_TILT_OFF", rcv.tilt_off_rad, G_CTRL, 0.005f, 1.0f, "rad", "push recovery: balance-only ends below this |tilt| (< RCV_TILT) ..."),
  PF("RCV_RATE_OFF", rcv.rate_off_radps, G_CTRL, 0.01f, 20.0f, "rad/s", "push recovery: ... and this |tilt rate| (< RCV_RATE)"),
  PF("RCV_CATCH_MAX", rcv.catch_max_s, G_CTRL, 0.05f, 10.0f, "s", "push recovery: longest balance-only phase"),
  PF("RCV_TAU_MAX", rcv.tau_max_nm, G_CTRL, 0.01f, 100.0f, "N.m", "push recovery: per-wheel torque cap while balancing only (the drive's range within it)"),
  PU("RCV_SPEED", rcv.speed_loop, G_CTRL, 0.0f, 1.0f, "", "push recovery: 0 balance only while catching, 1 keep the speed loop on the reference's speed (no position loop)"),
  PF("RCV_REJOIN_MAX", rcv.rejoin_max_s, G_CTRL, 0.05f, 30.0f, "s", "push recovery: longest rejoin phase"),
  /* the motor drive (motor.h; defaults: Pololu 37D 30:1 at 12 V, docs/model.md) */
  PU("MOT_DRIVE", mot.drive, G_MOT, 0.0f, 2.0f, "0/1/2", "0 torque-controlled driver (limits +-CTRL_TAU_MAX), 1 voltage PWM H-bridge, 2 ... with a current loop"),
  PF("MOT_KT", mot.kt_nm_per_a, G_MOT, 0.001f, 10.0f, "N.m/A", "motor torque constant at the gearbox output"),
  PF("MOT_KE", mot.ke_vs_per_rad, G_MOT, 0.001f, 10.0f, "V.s/rad", "motor back-EMF constant at the gearbox output"),
  PF("MOT_R", mot.r_ohm, G_MOT, 0.01f, 100.0f, "Ohm", "motor armature resistance"),
  PF("MOT_ETA", mot.eta, G_MOT, 0.05f, 1.0f, "1", "gearbox efficiency"),
  PF("MOT_TC", mot.tc_nm, G_MOT, 0.0f, 1.0f, "N.m", "gearbox Coulomb friction (feed-forward)"),
  PF("MOT_B", mot.b_nms_per_rad, G_MOT, 0.0f, 0.1f, "N.m.s/rad", "gearbox viscous friction (feed-forward)"),
  PF("MOT_W_STICK", mot.w_stick_radps, G_MOT, 0.01f, 10.0f, "rad/s", "friction feed-forward's sign blends over |w| below this"),
  PF("MOT_FF", mot.ff_friction, G_MOT, 0.0f, 1.0f, "1", "weight of the friction feed-forward"),
  PF("MOT_I_MAX", mot.i_max_a, G_MOT, 0.1f, 50.0f, "A", "motor current limit of the drive"),
  PF("MOT_DUTY_MAX", mot.duty_max, G_MOT, 0.1f, 1.0f, "1", "PWM duty limit"),
  PF("MOT_DUTY_DEAD", mot.duty_dead, G_MOT, 0.0f, 0.2f, "1", "H-bridge dead-time compensation added to |duty|"),
  PF("BATT_V_NOM", mot.vbat_nom_v, G_MOT, 1.0f, 100.0f, "V", "battery voltage used while the ADC reading is invalid"),
  PF("BATT_V_MIN", mot.vbat_min_v, G_MOT, 0.5f, 100.0f, "V", "a battery reading below this is invalid"),
  PF("BATT_V_MAX", mot.vbat_max_v, G_MOT, 1.0f, 100.0f, "V", "a battery reading above this is invalid"),
  PF("BATT_VDIV", mot.batt_vdiv, G_MOT, 1.0f, 100.0f, "1", "battery divider ratio V_batt / V_adc"),
  PF("BATT_TAU_S", mot.vbat_tau_s, G_MOT, 0.0f, 10.0f, "s", "low-pass time constant of the battery voltage"),
  PF("ADC_VREF", mot.adc_vref_v, G_MOT, 0.5f, 10.0f, "V", "ADC reference voltage (12-bit conversion)"),
  PF("MOT_LEAD_S", mot.lead_s, G_MOT, 0.0f, 0.1f, "s", "back-EMF uses the wheel speed predicted this far ahead"),
  PF("MOT_BEMF_COMP", mot.bemf_comp, G_MOT, 0.0f, 1.0f, "1", "share of the back-EMF the duty compensates (< 1 keeps motor damping)"),
  PF("MOT_ACC_TAU", mot.accel_tau_s, G_MOT, 0.0f, 1.0f, "s", "low-pass time constant of the predicted wheel acceleration"),
  /* the current loop (MOT_DRIVE 2; motor.h) */
  PF("MOT_CUR_GAIN", mot.cur_gain_v_per_a, G_MOT, 0.001f, 10.0f, "V/A", "current-sense gain (shunt x amplifier)"),
  PF("MOT_CUR_ZERO", mot.cur_zero_v, G_MOT, 0.0f, 10.0f, "V", "current-sense output at 0 A (before the calibrated offset)"),
  PF("MOT_CUR_KI", mot.cur_ki_v_per_as, G_MOT, 0.0f, 100000.0f, "V/A/s", "current loop: integral gain (ki dt / MOT_R per tick)"),
  PF("MOT_CUR_CAL_S", mot.cur_cal_s, G_MOT, 0.01f, 10.0f, "s", "current-sense zero-offset calibration window (disarmed, no duty)"),
  PF("MOT_CUR_CAL_MAX", mot.cur_cal_max_v, G_MOT, 0.001f, 2.0f, "V", "a calibrated |offset| beyond this is implausible (feed-forward only)"),
  PU("MOT_CUR_ADAPT", mot.cur_adapt, G_MOT, 0.0f, 2.0f, "0/1/2", "feed-forward constants from the current readings: 0 nominal, 1 identify each motor's Ke, 2 Ke and R"),
  PF("MOT_CUR_ID_T", mot.cur_adapt_t_s, G_MOT, 0.05f, 1000.0f, "s", "motor identification: memory (random-walk time to the prior's spread)"),
  PU("MOT_CUR_LAG", mot.cur_lag_ticks, G_MOT, 1.0f, 4.0f, "ticks", "ticks from a duty to the reading of its current"),
};

#define N_PARAMS ((uint32_t)(sizeof k_params / sizeof k_params[0]))
_Static_assert(sizeof k_params / sizeof k_params[0] == TWIP_PARAM_COUNT,
               "TWIP_PARAM_COUNT (twip.h) must equal the number of k_params entries");
_Static_assert(TWIP_PARAM_COUNT <= TWIP_PARAM_SORT_MAX,
               "more parameters than a uint8_t twip_fw_t.param_by_name can index: widen it");

/* ---- configuration --------------------------------------------------------- */
void twip_cfg_defaults(twip_cfg_t *cfg)
{
  if (cfg == NULL) {
    return;
  }
  cfg->rate_hz = 200.0f;
  cfg->tip_angle_rad = 0.7f;
  cfg->arm_max_tilt_rad = 0.35f;
  cfg->imu_fault_ticks = 10u;
  cfg->tick_gap = 10u;       /* 50 ms at 200 Hz: missed ticks up to this are integrated */
  cfg->tick_stall_s = 0.25f; /* a counter stalled longer: a tick fault (tick.h) */
  cfg->yaw0_rad = 0.0f;
  cfg->tag_height_m = 0.15f;
  cfg->uwb_max_age_s = 0.25f;
  cfg->uwb_cal_en = 0u;
  cfg->uwb_cal_x_m = 0.0f;
  cfg->uwb_cal_y_m = 0.0f;
  cfg->uwb_cal_gate_m = 0.5f;
  cfg->uwb_cal_n_min = 0u; /* no minimum (the calibration itself is off); docs/firmware.md */
  cfg->stop_decel_mps2 = 0.5f;
  cfg->stop_wdecel_radps2 = 3.0f;
  cfg->imu_boot_req = 1u; /* arming needs the IMU start-up and gyro calibration (twip_imu_boot) */
  cfg->cal_time_s = 0.5f;
  cfg->att_trim_cal = 0u;
  cfg->att_cal_tilt_rad = 0.0f;
  cfg->boot = twip_mpu_boot_cfg_default;
  /* System tuning: DLPF_CFG 1 (188 Hz, 1.9 ms gyro delay) rather than the
   * module default 3 (42 Hz, 4.8 ms). With a 5 ms computation delay and a
   * 10 ms motor lag, 4.8 ms more sustained 20-26 deg tilt swings in the
   * realistic world; DLPF 1 holds the tilt within about 1 deg (docs/firmware.md). */
  cfg->boot.dlpf_cfg = 1u;
  cfg->cal = twip_gyrocal_cfg_default;
  cfg->imu = twip_imu_cfg_default;
  cfg->att = twip_attitude_cfg_default;
  cfg->odo = twip_odometry_cfg_default;
  cfg->uwb = twip_uwb_cfg_default;
  cfg->est = twip_estimator_cfg_default;
  cfg->traj = twip_traj_cfg_default; /* REF_MODE 0: the paper's raw references (section 3.7) */
  cfg->ctrl = twip_control_cfg_default;
  cfg->link = twip_link_cfg_default;
  cfg->sup = twip_supervisor_cfg_default;
  cfg->tc = twip_traction_cfg_default;
  cfg->rcv = twip_recovery_cfg_default;
  cfg->mot = twip_motor_cfg_default;

  /* System tuning. The module defaults above are each module's standalone
   * values (the controller's were tuned on the true state). With the
   * firmware's own estimation in the loop, these were chosen by a closed-loop
   * search through the full SIL (tools/tuning/tune_sil.py; docs/firmware.md):
   * - a slower complementary filter with a tight accelerometer gate, so the
   *   release transient's accelerometer corruption does not linger in theta;
   * - a faster odometry velocity loop (less lag in the speed channel);
   * - outer/surface gains that settle the tilt sooner after release. */
  cfg->att.tau_s = 1.2f;
  cfg->att.accel_gate = 0.03f;
  cfg->odo.vel_bandwidth_hz = 25.0f;
  cfg->odo.accel_tau_s = 0.02f;
  /* outer B and outer D, each with its own gains: tools/tuning/tune_outer.py,
   * the same procedure for both laws (docs/model.md section 2.2 and section 2.3); B with
   * its backstepping coupling active (lambda1 >= 0.433) and its whole e_x gain
   * lambda2 + lambda1 w_r tanh(w_r) within the cascade constraint */
  cfg->ctrl.lambda1 = 0.5f;
  cfg->ctrl.lambda2 = 0.25f;
  cfg->ctrl.lambda3 = 23.09f;
  cfg->ctrl.lambda4 = 30.0f;
  cfg->ctrl.d_lambda2 = 0.357f;
  cfg->ctrl.d_lambda3 = 23.09f;
  cfg->ctrl.d_lambda4 = 19.49f;
  cfg->ctrl.c2 = 1.45f;
  cfg->ctrl.c3 = 6.94f;
  cfg->ctrl.c4 = -6.44f;
  cfg->ctrl.v_filter_hz = 9.74f;
}

/** Fill the fields derived from the top-level settings (periods, heights). */
static twip_status_t derive(twip_cfg_t *c)
{
  if (!twip_finite(c->rate_hz) || !twip_finite(c->tip_angle_rad) ||
      !twip_finite(c->arm_max_tilt_rad) || !twip_finite(c->yaw0_rad) ||
      !twip_finite(c->tag_height_m) || !twip_finite(c->uwb_max_age_s) ||
      !twip_finite(c->stop_decel_mps2) || !twip_finite(c->stop_wdecel_radps2) ||
      !twip_finite(c->cal_time_s) || !twip_finite(c->uwb_cal_x_m) ||
      !twip_finite(c->uwb_cal_y_m) || !twip_finite(c->uwb_cal_gate_m) ||
      !twip_finite(c->att_cal_tilt_rad) || !twip_finite(c->tick_stall_s)) {
    return TWIP_ERR_NAN;
  }
  if (c->rate_hz < 100.0f || c->rate_hz > 1000.0f || c->tip_angle_rad <= 0.0f ||
      c->tip_angle_rad > 1.5f || c->arm_max_tilt_rad < 0.0f ||
      c->arm_max_tilt_rad > c->tip_angle_rad || c->uwb_max_age_s <= 0.0f ||
      c->uwb_max_age_s > 10.0f || c->tag_height_m < 0.0f || c->tag_height_m > 2.0f ||
      c->stop_decel_mps2 < 0.05f || c->stop_decel_mps2 > 10.0f || c->stop_wdecel_radps2 < 0.1f ||
      c->stop_wdecel_radps2 > 50.0f || c->imu_boot_req > 1u || c->cal_time_s < 0.05f ||
      c->cal_time_s > 30.0f || c->uwb_cal_en > 1u || fabsf(c->uwb_cal_x_m) > 1000.0f ||
      fabsf(c->uwb_cal_y_m) > 1000.0f || c->uwb_cal_gate_m < 0.01f || c->uwb_cal_gate_m > 5.0f ||
      c->uwb_cal_n_min > 10000u ||
      c->att_trim_cal > 1u || fabsf(c->att_cal_tilt_rad) > 0.5f || c->tick_gap < 1u ||
      c->tick_gap > TWIP_TICK_GAP_MAX || c->tick_stall_s < 0.01f || c->tick_stall_s > 5.0f) {
    return TWIP_ERR_RANGE;
  }
  c->boot.gyro_fs_sel = c->imu.gyro_fs_sel;
  c->boot.accel_fs_sel = c->imu.accel_fs_sel;
  const twip_status_t bst = twip_mpu_boot_cfg_check(&c->boot);
  if (bst != TWIP_OK) {
    return bst;
  }
  const twip_status_t lst = twip_link_cfg_check(&c->link);
  if (lst != TWIP_OK) {
    return lst;
  }
  const float dt = 1.0f / c->rate_hz;
  c->att.dt_s = dt;
  c->odo.dt_s = dt;
  c->est.dt_s = dt;
  c->ctrl.dt_s = dt;
  c->tc.dt_s = dt;
  c->tc.wheel_radius_m = c->odo.wheel_radius_m;
  c->tc.half_track_m = c->odo.half_track_m;
  c->tc.mount_height_m = c->att.mount_height_m;
  c->mot.dt_s = dt;
  c->est.tag_height_m = c->tag_height_m;
  c->est.axle_height_m = c->ctrl.plant.r_m;
  for (uint32_t i = 0; i < TWIP_UWB_N_ANCHORS; i++) {
    for (uint32_t j = 0; j < 3u; j++) {
      c->est.anchor_m[i][j] = c->uwb.anchor_m[i][j];
    }
  }
  c->uwb.max_age_ticks = (uint32_t)ceilf(c->uwb_max_age_s * c->rate_hz);
  c->cal.n_samples = (uint32_t)ceilf(c->cal_time_s * c->rate_hz);
  c->cal.g_mps2 = c->att.g_mps2;
  /* the supervisor's settings that are top-level parameters */
  c->sup.dt_s = dt;
  c->sup.tip_angle_rad = c->tip_angle_rad;
  c->sup.arm_max_tilt_rad = c->arm_max_tilt_rad;
  c->sup.imu_fault_ticks = c->imu_fault_ticks;
  c->sup.stop_decel_mps2 = c->stop_decel_mps2;
  c->sup.stop_wdecel_radps2 = c->stop_wdecel_radps2;
  c->sup.fs_hold_ticks = (uint32_t)ceilf(c->link.fs_hold_s * c->rate_hz);
  c->sup.fs_stop_ticks = (uint32_t)ceilf(c->link.fs_stop_s * c->rate_hz);
  /* the tick policy (tick.h) */
  c->clk.gap_max = c->tick_gap;
  c->clk.stall_max = (uint32_t)ceilf(c->tick_stall_s * c->rate_hz);
  c->clk.ok_ticks = (uint32_t)ceilf(TWIP_TICK_OK_S * c->rate_hz);
  const twip_status_t kst = twip_tick_cfg_check(&c->clk);
  if (kst != TWIP_OK) {
    return kst;
  }
  return twip_supervisor_cfg_check(&c->sup);
}

/* Where init_into() puts each module's context: the live modules, or the
 * scratch area where a configuration is tried without touching them. */
typedef struct {
  twip_imu_t *imu;
  twip_attitude_t *att;
  twip_odometry_t *odo;
  twip_uwb_t *uwb;
  twip_estimator_t *est;
  twip_traj_t *traj;
  twip_control_t *ctrl;
  twip_gyrocal_t *cal;
  const twip_path_t *path; /* the loaded path, NULL if none */
  twip_traction_t *tc;
  twip_motor_t *mot;
  twip_recovery_t *rcv;
} module_set_t;

/* Initialise the modules of `groups` from `c`; stops at the first refusal. */
static twip_status_t init_into(const module_set_t *m, const twip_cfg_t *c, uint32_t groups)
{
  twip_status_t st = TWIP_OK;
  if (st == TWIP_OK && (groups & G_IMU) != 0u) {
    st = twip_imu_init(m->imu, &c->imu);
  }
  if (st == TWIP_OK && (groups & G_ATT) != 0u) {
    st = twip_attitude_init(m->att, &c->att);
  }
  if (st == TWIP_OK && (groups & G_ODO) != 0u) {
    st = twip_odometry_init(m->odo, &c->odo);
  }
  if (st == TWIP_OK && (groups & G_UWB) != 0u) {
    st = twip_uwb_init(m->uwb, &c->uwb);
  }
  if (st == TWIP_OK && (groups & G_EST) != 0u) {
    st = twip_estimator_init(m->est, &c->est);
    if (st == TWIP_OK) {
      st = twip_estimator_set_heading(m->est, c->yaw0_rad);
    }
  }
  if (st == TWIP_OK && (groups & G_TRAJ) != 0u) {
    st = twip_traj_init_path(m->traj, &c->traj, m->path);
  }
  if (st == TWIP_OK && (groups & G_CTRL) != 0u) {
    st = twip_control_init(m->ctrl, &c->ctrl);
  }
  /* traction control: its own TC_* (G_CTRL) and the r, D, h it derives */
  if (st == TWIP_OK && (groups & (G_CTRL | G_ODO | G_ATT)) != 0u) {
    st = twip_traction_init(m->tc, &c->tc);
  }
  if (st == TWIP_OK && (groups & G_CTRL) != 0u) {
    st = twip_recovery_init(m->rcv, &c->rcv, 1.0f / c->rate_hz);
  }
  if (st == TWIP_OK && (groups & G_CAL) != 0u) {
    st = twip_gyrocal_init(m->cal, &c->cal);
  }
  if (st == TWIP_OK && (groups & G_MOT) != 0u) {
    st = twip_motor_init(m->mot, &c->mot);
  }
  return st;
}

/* (Re)initialise the live modules of `groups`. */
static twip_status_t init_modules(twip_fw_t *fw, const twip_cfg_t *c, uint32_t groups)
{
  const module_set_t m = {&fw->imu, &fw->att, &fw->odo, &fw->uwb, &fw->est, &fw->traj, &fw->ctrl, &fw->cal,
                          fw->path_loaded ? &fw->path : NULL, &fw->tc,
                          &fw->mot, &fw->rcv};
  return init_into(&m, c, groups);
}

/* Validate cfg with every module of `groups`, in the firmware's scratch area
 * (static memory, one module at a time), without touching the live modules. */
static twip_status_t try_modules_path(twip_fw_t *fw, const twip_cfg_t *c, uint32_t groups,
                                      const twip_path_t *path)
{
  const module_set_t m = {&fw->scratch.imu, &fw->scratch.att, &fw->scratch.odo, &fw->scratch.uwb,
                          &fw->scratch.est, &fw->scratch.traj, &fw->scratch.ctrl, &fw->scratch.cal,
                          path, &fw->scratch.tc, &fw->scratch.mot, &fw->scratch.rcv};
  return init_into(&m, c, groups);
}

/* As try_modules_path with the loaded path (fw initialised). */
static twip_status_t try_modules(twip_fw_t *fw, const twip_cfg_t *c, uint32_t groups)
{
  return try_modules_path(fw, c, groups, fw->path_loaded ? &fw->path : NULL);
}

twip_status_t twip_init(twip_fw_t *fw, const twip_cfg_t *cfg)
{
  if (fw == NULL || cfg == NULL) {
    return TWIP_ERR_NULL;
  }
  /* the candidate configuration in the object's scratch copy, not on the
   * stack (a twip_cfg_t is about 1 KiB: the -O2 image's frame budget is 1,024 B,
   * docs/target.md); a refused cfg leaves only scratch written, as before */
  twip_cfg_t *c = &fw->scratch_cfg;
  if (c != cfg) {
    *c = *cfg;
  }
  twip_status_t st = derive(c);
  if (st != TWIP_OK) {
    return st;
  }
  st = try_modules_path(fw, c, G_ALL, NULL); /* fw not initialised yet: no path */
  if (st != TWIP_OK) {
    return st;
  }
  /* zero in place, all but the candidate: a zero-initialised twip_fw_t on the
   * stack would double the object's 10.9 KiB (the path alone is 2 KiB) against
   * a 16 KiB RAM budget */
  unsigned char *bytes = (unsigned char *)fw;
  const size_t keep0 = offsetof(twip_fw_t, scratch_cfg);
  const size_t keep1 = keep0 + sizeof fw->scratch_cfg;
  for (size_t i = 0; i < sizeof *fw; ++i) {
    if (i < keep0 || i >= keep1) {
      bytes[i] = 0u;
    }
  }
  fw->cfg = *c;
  /* the name index (cannot fail: N_PARAMS == TWIP_PARAM_COUNT <= 255, checked above) */
  (void)twip_param_sort(k_params, N_PARAMS, fw->param_by_name, TWIP_PARAM_COUNT, fw->param_first);
  st = init_modules(fw, &fw->cfg, G_ALL);
  if (st == TWIP_OK) {
    st = twip_link_init(&fw->link, &fw->cfg.link);
  }
  if (st == TWIP_OK) {
    st = twip_supervisor_init(&fw->sup, &fw->cfg.sup);
  }
  if (st == TWIP_OK) {
    st = twip_tick_init(&fw->clk, &fw->cfg.clk);
  }
  return st;
}

/* ---- IMU start-up and gyro calibration ---------------------------------------- */
/* Restart the calibration when the IMU was booted successfully. */
static void cal_restart(twip_fw_t *fw)
{
  if (fw->boot.state == TWIP_BOOT_OK) {
    (void)twip_gyrocal_start(&fw->cal);
  }
}

/* After a parameter write re-initialised `groups`: keep the boot/calibration
 * consistent with what the device and the modules now hold. */
static void after_reinit(twip_fw_t *fw, uint32_t groups)
{
  if ((groups & G_BOOT) != 0u && fw->boot.state != TWIP_BOOT_NONE) {
    const twip_mpu_boot_info_t zero = {0};
    fw->boot = zero; /* the device still runs the old registers: boot again */
    fw->boot_attempted = true;
    (void)twip_gyrocal_init(&fw->cal, &fw->cfg.cal);
    return;
  }
  if ((groups & (G_CAL | G_IMU)) != 0u) {
    if ((groups & G_CAL) == 0u) {
      (void)twip_gyrocal_init(&fw->cal, &fw->cfg.cal); /* mount changed: bias axes changed */
    }
    cal_restart(fw);
  }
  if ((groups & G_ATT) != 0u && fw->cal.state == TWIP_CAL_DONE) {
    (void)twip_attitude_set_gyro_bias(&fw->att, fw->cal.bias_radps); /* init zeroed it */
    (void)twip_attitude_set_accel_ref(&fw->att, fw->cal.accel_norm_mps2); /* ... and this */
  }
}

twip_status_t twip_imu_boot(twip_fw_t *fw, const twip_board_t *board)
{
  if (fw == NULL) {
    return TWIP_ERR_NULL;
  }
  if (twip_supervisor_armed(&fw->sup)) {
    return TWIP_ERR_STATE;
  }
  fw->boot_attempted = true;
  (void)twip_gyrocal_init(&fw->cal, &fw->cfg.cal);
  const twip_status_t st = twip_mpu_boot_run(board, &fw->cfg.boot, &fw->boot);
  if (st == TWIP_OK) {
    cal_restart(fw);
  }
  return st;
}

twip_status_t twip_level_calibrate(twip_fw_t *fw)
{
  if (fw == NULL) {
    return TWIP_ERR_NULL;
  }
  if (twip_supervisor_armed(&fw->sup) || fw->boot.state != TWIP_BOOT_OK) {
    return TWIP_ERR_STATE;
  }
  const int32_t idx = twip_param_index("ATT_TRIM_CAL");
  const twip_status_t st = (idx < 0) ? TWIP_ERR_NOT_FOUND
                                     : twip_param_write(fw, (uint32_t)idx, 1.0f); /* restarts the calibration */
  if (st == TWIP_OK) {
    fw->level_cal_once = true;
  }
  return st;
}

twip_status_t twip_get_imu_boot(const twip_fw_t *fw, twip_mpu_boot_info_t *boot, twip_gyrocal_t *cal)
{
  if (fw == NULL) {
    return TWIP_ERR_NULL;
  }
  if (boot != NULL) {
    *boot = fw->boot;
  }
  if (cal != NULL) {
    *cal = fw->cal;
  }
  return TWIP_OK;
}

/* Why the IMU start-up/calibration refuses arming (TWIP_REASON_NONE: ready). */
static uint8_t boot_check(const twip_fw_t *fw)
{
  if (fw->cfg.imu_boot_req == 0u && !fw->boot_attempted) {
    return TWIP_REASON_NONE; /* the board configured the IMU itself (IMU_BOOT_REQ = 0) */
  }
  if (fw->boot.state == TWIP_BOOT_NONE) {
    return TWIP_REASON_IMU_NOT_BOOTED;
  }
  if (fw->boot.state != TWIP_BOOT_OK) {
    return TWIP_REASON_IMU_BOOT_FAILED;
  }
  if (fw->cal.state == TWIP_CAL_FAILED) {
    return TWIP_REASON_CAL_FAILED;
  }
  if (fw->cal.state != TWIP_CAL_DONE) {
    return TWIP_REASON_NOT_CALIBRATED;
  }
  return TWIP_REASON_NONE;
}

/* One calibration step in IDLE, disarmed; the bias goes to the attitude filter
 * when the window completes and the filter restarts from the accelerometer. */
static void cal_step(twip_fw_t *fw, bool imu_good)
{
  if (fw->cal.state != TWIP_CAL_RUNNING || twip_supervisor_armed(&fw->sup)) {
    return;
  }
  (void)twip_gyrocal_update(&fw->cal, imu_good ? &fw->imu_sample : NULL);
  if (fw->cal.state == TWIP_CAL_DONE) {
    if (twip_attitude_set_gyro_bias(&fw->att, fw->cal.bias_radps) != TWIP_OK) {
      fw->cal.state = TWIP_CAL_FAILED;
      return;
    }
    if (fw->cfg.att_trim_cal != 0u) {
      /* the level calibration (as ArduPilot's accelerometer level calibration
       * sets AHRS_TRIM_Y): the still window's mean specific force against the
       * stand's known tilt gives the trim, kept as the parameter ATT_TRIM_Y */
      float trim = 0.0f;
      const bool ok = twip_attitude_level_trim(fw->cal.accel_mean_mps2, fw->cfg.att_cal_tilt_rad,
                                               &trim) == TWIP_OK &&
                      twip_attitude_set_trim(&fw->att, trim) == TWIP_OK;
      if (fw->level_cal_once) {
        fw->level_cal_once = false; /* the one-shot calibration: done, good or not */
        fw->cfg.att_trim_cal = 0u;
      }
      if (!ok) {
        fw->cal.state = TWIP_CAL_FAILED;
        return;
      }
      fw->cfg.att.trim_y_rad = trim;
    }
    /* the accelerometer gate compares with this unit's own 1 g (its offsets and
     * scale errors would otherwise close the gate for good: docs/firmware.md) */
    (void)twip_attitude_set_accel_ref(&fw->att, fw->cal.accel_norm_mps2);
    /* restart what integrated the biased rate: the tilt (from the
     * accelerometer) and the odometry's velocity loop (wheel speed uses the
     * tilt rate), so neither carries a transient of the bias step */
    (void)twip_attitude_reset(&fw->att);
    (void)twip_attitude_update(&fw->att, &fw->imu_sample, 0.0f); /* ready this tick */
    (void)twip_odometry_init(&fw->odo, &fw->cfg.odo);
  }
}

/* ---- parameters ------------------------------------------------------------ */
uint32_t twip_param_count(void)
{
  return N_PARAMS;
}

const twip_param_desc_t *twip_param_desc(uint32_t index)
{
  return (index < N_PARAMS) ? &k_params[index] : NULL;
}

int32_t twip_param_index(const char *name)
{
  return twip_param_find(k_params, N_PARAMS, name);
}

int32_t twip_param_index_fw(const twip_fw_t *fw, const char *name)
{
  if (fw == NULL) {
    return twip_param_find(k_params, N_PARAMS, name);
  }
  return twip_param_find_sorted(k_params, N_PARAMS, fw->param_by_name, fw->param_first, name);
}

twip_status_t twip_param_read(const twip_fw_t *fw, uint32_t index, float *value)
{
  if (fw == NULL || value == NULL) {
    return TWIP_ERR_NULL;
  }
  if (index >= N_PARAMS) {
    return TWIP_ERR_NOT_FOUND;
  }
  *value = twip_param_get(&k_params[index], &fw->cfg);
  return TWIP_OK;
}

/* Entry index's default, built in the caller's scratch configuration c. */
static twip_status_t param_default_in(twip_cfg_t *c, uint32_t index, float *value)
{
  if (value == NULL) {
    return TWIP_ERR_NULL;
  }
  if (index >= N_PARAMS) {
    return TWIP_ERR_NOT_FOUND;
  }
  twip_cfg_defaults(c);
  *value = twip_param_get(&k_params[index], c);
  return TWIP_OK;
}

twip_status_t twip_param_default(uint32_t index, float *value)
{
  twip_cfg_t c;
  return param_default_in(&c, index, value);
}

twip_status_t twip_param_default_fw(twip_fw_t *fw, uint32_t index, float *value)
{
  if (fw == NULL) {
    return TWIP_ERR_NULL;
  }
  return param_default_in(&fw->scratch_cfg, index, value);
}

/* ---- UWB range-offset calibration at the stand --------------------------------- */
static void uwb_cal_clear(twip_fw_t *fw)
{
  for (uint32_t i = 0; i < TWIP_UWB_N_ANCHORS; i++) {
    fw->uwb_cal_sum_m[i] = 0.0f;
    fw->uwb_cal_n[i] = 0u;
    fw->uwb_bias_m[i] = 0.0f;
  }
}

/* While disarmed in IDLE at the surveyed stand (UWB_CAL_X/Y, heading EST_YAW0),
 * average each anchor's (range - expected range); the tag leans with theta. */
static void uwb_cal_step(twip_fw_t *fw, const twip_inputs_t *in, float theta)
{
  const twip_cfg_t *c = &fw->cfg;
  if (c->uwb_cal_en == 0u || twip_supervisor_armed(&fw->sup) ||
      twip_supervisor_mode(&fw->sup) != TWIP_MODE_IDLE || !fw->att.initialised) {
    return;
  }
  const float lean = c->tag_height_m * sinf(theta);
  const float tx = c->uwb_cal_x_m + lean * cosf(c->yaw0_rad);
  const float ty = c->uwb_cal_y_m + lean * sinf(c->yaw0_rad);
  const float tz = c->ctrl.plant.r_m + c->tag_height_m * cosf(theta);
  for (uint32_t i = 0; i < TWIP_UWB_N_ANCHORS; i++) {
    const float r = in->uwb_range_m[i];
    if ((in->uwb_new_mask & (1u << i)) == 0u || !twip_finite(r)) {
      continue;
    }
    const float dx = tx - c->uwb.anchor_m[i][0];
    const float dy = ty - c->uwb.anchor_m[i][1];
    const float dz = tz - c->uwb.anchor_m[i][2];
    const float res = r - sqrtf(dx * dx + dy * dy + dz * dz);
    if (fabsf(res) <= c->uwb_cal_gate_m && fw->uwb_cal_n[i] < UINT32_MAX) {
      fw->uwb_cal_sum_m[i] += res;
      fw->uwb_cal_n[i]++;
      fw->uwb_bias_m[i] = fw->uwb_cal_sum_m[i] / (float)fw->uwb_cal_n[i];
    }
  }
}

twip_status_t twip_param_write(twip_fw_t *fw, uint32_t index, float value)
{
  if (fw == NULL) {
    return TWIP_ERR_NULL;
  }
  if (index >= N_PARAMS) {
    return TWIP_ERR_NOT_FOUND;
  }
  const twip_param_desc_t *d = &k_params[index];
  if (twip_supervisor_armed(&fw->sup) && (d->groups & P_ARMED) == 0u) {
    return TWIP_ERR_STATE;
  }
  twip_cfg_t *trial = &fw->scratch_cfg;
  *trial = fw->cfg;
  twip_status_t st = twip_param_put(d, trial, value);
  if (st == TWIP_OK) {
    st = derive(trial);
  }
  if (st == TWIP_OK) {
    st = try_modules(fw, trial, d->groups);
  }
  if (st != TWIP_OK) {
    return st;
  }
  fw->cfg = *trial;
  if (memcmp(&fw->sup.cfg, &fw->cfg.sup, sizeof fw->cfg.sup) != 0) {
    (void)twip_supervisor_set_cfg(&fw->sup, &fw->cfg.sup); /* checked by derive; keeps the state */
  }
  if (memcmp(&fw->clk.cfg, &fw->cfg.clk, sizeof fw->cfg.clk) != 0) {
    (void)twip_tick_set_cfg(&fw->clk, &fw->cfg.clk); /* checked by derive; keeps the clock */
  }
  st = init_modules(fw, &fw->cfg, (uint32_t)(d->groups & G_ALL));
  after_reinit(fw, d->groups);
  if ((d->groups & (G_UWB | G_EST)) != 0u) {
    uwb_cal_clear(fw); /* the stand, the anchors or the heading changed: measure again */
  }
  return st;
}

twip_status_t twip_path_load(twip_fw_t *fw, const twip_path_t *path)
{
  if (fw == NULL || path == NULL) {
    return TWIP_ERR_NULL;
  }
  if (twip_supervisor_armed(&fw->sup)) {
    return TWIP_ERR_STATE;
  }
  const twip_status_t st = twip_path_validate(path, NULL);
  if (st != TWIP_OK) {
    return st; /* nothing changed */
  }
  fw->path = *path;
  fw->path_loaded = true;
  if (fw->cfg.traj.type == TWIP_TRAJ_PATH) {
    return twip_traj_init_path(&fw->traj, &fw->cfg.traj, &fw->path);
  }
  return TWIP_OK;
}

/* ---- the supervisor (supervisor.h): arming, modes, failsafes ------------------- */
/* Ticks a GCS heartbeat is old at tick now (0 if it is from a later tick;
 * wrap-safe: tick.h). */
static uint32_t gcs_age_ticks(const twip_fw_t *fw, uint32_t now)
{
  const int32_t d = tick_diff(now, fw->link.gcs_hb_tick);
  return (d > 0) ? (uint32_t)d : 0u;
}

static uint32_t seconds_to_ticks(const twip_fw_t *fw, float s)
{
  return (uint32_t)ceilf(s * fw->cfg.rate_hz);
}

/* The stand's range calibration has what TRACK needs (UWB_CAL_N per anchor),
 * or none is asked for. */
static bool uwb_cal_done(const twip_fw_t *fw)
{
  if (fw->cfg.uwb_cal_en == 0u) {
    return true;
  }
  for (uint32_t i = 0; i < TWIP_UWB_N_ANCHORS; i++) {
    if (fw->uwb_cal_n[i] < (uint32_t)fw->cfg.uwb_cal_n_min) {
      return false;
    }
  }
  return true;
}

/* What the supervisor's guards and actions see at tick now. */
static twip_sup_ctx_t sup_ctx(const twip_fw_t *fw, uint32_t now)
{
  twip_sup_ctx_t x;
  x.now_tick = now;
  x.have_tick = fw->have_tick;
  x.boot_reason = boot_check(fw);
  x.att_ready = fw->att.initialised;
  x.theta_rad = fw->att.theta_rad;
  x.pos_valid = fw->est.pos_valid;
  x.uwb_cal_done = uwb_cal_done(fw);
  x.gcs_seen = fw->link.gcs_seen;
  x.gcs_age_ticks = gcs_age_ticks(fw, now);
  x.v_ref_mps = fw->ctrl_out.v_ref_mps;
  x.w_ref_radps = fw->ctrl_out.w_ref_radps;
  x.v_mps = fw->state.v_mps;
  x.tick_fault = fw->clk.fault != (uint8_t)TWIP_TICK_EV_NONE;
  return x;
}

/* Carry out the effects of an accepted transition. */
static twip_status_t sup_effects(twip_fw_t *fw, uint32_t fx)
{
  if ((fx & TWIP_SUP_FX_RESET_CTRL) != 0u) {
    return twip_control_reset(&fw->ctrl);
  }
  return TWIP_OK;
}

uint8_t twip_arm_check(const twip_fw_t *fw)
{
  if (fw == NULL) {
    return TWIP_REASON_INTERNAL;
  }
  const twip_sup_ctx_t x = sup_ctx(fw, fw->tick);
  return twip_supervisor_prearm(&fw->sup, &x);
}

uint8_t twip_mode_check(const twip_fw_t *fw, uint8_t mode)
{
  if (fw == NULL) {
    return TWIP_REASON_INTERNAL;
  }
  if (mode > TWIP_MODE_MANUAL) {
    return TWIP_REASON_BAD_PARAM;
  }
  const twip_sup_ctx_t x = sup_ctx(fw, fw->tick);
  const uint8_t why = twip_supervisor_check(&fw->sup, &x, (uint8_t)(TWIP_SUP_EV_MODE_IDLE + mode));
  return (why == TWIP_SUP_IGNORED) ? (uint8_t)TWIP_REASON_INTERNAL : why;
}

twip_status_t twip_arm(twip_fw_t *fw, bool arm)
{
  if (fw == NULL) {
    return TWIP_ERR_NULL;
  }
  const twip_sup_ctx_t x = sup_ctx(fw, fw->tick);
  uint32_t fx = 0u;
  if (!arm) {
    (void)twip_supervisor_dispatch(&fw->sup, &x, TWIP_SUP_EV_DISARM, &fx);
    return TWIP_OK;
  }
  if (twip_supervisor_dispatch(&fw->sup, &x, TWIP_SUP_EV_ARM, &fx) != TWIP_REASON_NONE) {
    return TWIP_ERR_STATE;
  }
  const twip_status_t st = sup_effects(fw, fx);
  if (st != TWIP_OK) {
    (void)twip_supervisor_dispatch(&fw->sup, &x, TWIP_SUP_EV_DISARM, NULL);
  }
  return st;
}

twip_status_t twip_set_mode(twip_fw_t *fw, uint8_t mode)
{
  if (fw == NULL) {
    return TWIP_ERR_NULL;
  }
  if (mode > TWIP_MODE_MANUAL) {
    return TWIP_ERR_RANGE;
  }
  const twip_sup_ctx_t x = sup_ctx(fw, fw->tick);
  uint32_t fx = 0u;
  if (twip_supervisor_dispatch(&fw->sup, &x, (uint8_t)(TWIP_SUP_EV_MODE_IDLE + mode), &fx) !=
      TWIP_REASON_NONE) {
    return TWIP_ERR_STATE;
  }
  return sup_effects(fw, fx);
}
/* MANUAL: the joystick's speed and yaw-rate commands at tick now (zero when stale). */
static void manual_command(const twip_fw_t *fw, uint32_t now, float *v_d, float *w_d)
{
  const twip_link_t *l = &fw->link;
  *v_d = 0.0f;
  *w_d = 0.0f;
  const int32_t age = tick_diff(now, l->man_tick); /* wrap-safe (tick.h) */
  if (!l->man_seen || age < 0 || (uint32_t)age > seconds_to_ticks(fw, fw->cfg.link.man_timeout_s)) {
    return;
  }
  *v_d = l->man_x * fw->cfg.link.man_v_max_mps;
  *w_d = l->man_r * fw->cfg.link.man_w_max_radps;
}

/* ---- the control tick -------------------------------------------------------- */
/* Ticks of trajectory clock after which whole laps are folded out (2^17: 655 s
 * at 200 Hz, where a float32 time still resolves 0.06 ms). */
#define TRAJ_FOLD_TICKS 131072u

/* The trajectory time at tick now (TRACK): counted in integer ticks from the
 * TRACK start (wrap-safe), plus a float base that holds what whole laps were
 * folded out (twip_traj_fold_s), plus the push recovery's shift. Until the
 * first fold it is exactly (now - start) / rate + shift. */
static float traj_clock_s(twip_fw_t *fw, uint32_t now)
{
  const uint32_t start = twip_supervisor_track_start_tick(&fw->sup);
  if (start != fw->traj_start_tick) { /* a new TRACK: its clock from 0 */
    fw->traj_start_tick = start;
    fw->traj_base_tick = start;
    fw->traj_base_s = 0.0f;
  }
  const float rate = fw->cfg.rate_hz;
  uint32_t n = now - fw->traj_base_tick;
  if (tick_diff(now, fw->traj_base_tick) < 0) {
    n = 0u; /* before the start (t = 0 is the tick after the mode change) */
  } else if (n >= TRAJ_FOLD_TICKS) {
    const float t = fw->traj_base_s + (float)n / rate;
    fw->traj_base_s = twip_traj_fold_s(&fw->traj, t, fabsf(fw->rcv.shift_s));
    fw->traj_base_tick = now;
    n = 0u;
  }
  /* the push recovery's shift, never before the path's start (recovery.h) */
  const float t_clock = fw->traj_base_s + (float)n / rate;
  return t_clock + twip_recovery_floor_shift(&fw->rcv, -t_clock);
}

static void note(twip_status_t *first, twip_status_t st)
{
  if (*first == TWIP_OK && st != TWIP_OK) {
    *first = st;
  }
}

/* The battery ADC and the achievable wheel torques into the controller
 * (motor.h). MOT_DRIVE = 0: the fixed +-CTRL_TAU_MAX (nothing else changes). */
static void motor_limits(twip_fw_t *fw, const twip_inputs_t *in, float theta_rate, bool armed,
                         uint32_t *flags)
{
  if (fw->cfg.mot.drive == 0u) { /* a torque-controlled driver: the battery is not used */
    (void)twip_motor_limits(&fw->mot, 0.0f, 0.0f, fw->cfg.ctrl.tau_wheel_max_nm);
    (void)twip_control_set_wheel_limits(&fw->ctrl, false, 0.0f, 0.0f, 0.0f, 0.0f);
    return;
  }
  if (twip_motor_battery(&fw->mot, in->adc_vbat_raw, in->adc_vbat_valid) != TWIP_OK) {
    *flags |= TWIP_FLAG_VBAT_INVALID;
  }
  if (fw->cfg.mot.drive == 2u) {
    /* the current-sense readings (calibrated while disarmed): an invalid one,
     * or no calibration, leaves that wheel feed-forward only (motor.h) */
    if (in->adc_cur_valid == 0u) {
      twip_motor_current_none(&fw->mot, !armed);
      *flags |= TWIP_FLAG_CUR_FALLBACK;
    } else if (twip_motor_current(&fw->mot, in->adc_cur_raw, 1u, !armed, fw->odo.counts,
                                  fw->odo.rad_per_count) != TWIP_OK ||
               fw->mot.cur_cal != (uint8_t)TWIP_MOTOR_CAL_OK) {
      *flags |= TWIP_FLAG_CUR_FALLBACK;
    }
  }
  float wl = 0.0f;
  float wr = 0.0f;
  (void)twip_odometry_get_wheel_rates(&fw->odo, &wl, &wr);
  /* the motors sit on the body: their speed is the wheel's relative to it */
  /* the cap: CTRL_TAU_MAX, or RCV_TAU_MAX while a push recovery balances only */
  const float cap = fw->ctrl.rcv_tau_nm > 0.0f ? fw->ctrl.rcv_tau_nm : fw->cfg.ctrl.tau_wheel_max_nm;
  (void)twip_motor_limits(&fw->mot, wl - theta_rate, wr - theta_rate, cap);
  float lo_l = 0.0f;
  float hi_l = 0.0f;
  float lo_r = 0.0f;
  float hi_r = 0.0f;
  (void)twip_motor_get_limits(&fw->mot, &lo_l, &hi_l, &lo_r, &hi_r);
  (void)twip_control_set_wheel_limits(&fw->ctrl, true, lo_l, hi_l, lo_r, hi_r);
}

twip_status_t twip_step(twip_fw_t *fw, const twip_inputs_t *in, twip_outputs_t *out)
{
  if (out == NULL) {
    return TWIP_ERR_NULL;
  }
  out->tau_left_nm = 0.0f;
  out->tau_right_nm = 0.0f;
  out->duty_left = 0.0f;
  out->duty_right = 0.0f;
  out->flags = 0u;
  out->status = TWIP_OK;
  if (fw == NULL || in == NULL) {
    out->status = TWIP_ERR_NULL;
    return TWIP_ERR_NULL;
  }
  out->mode = twip_supervisor_mode(&fw->sup);
  /* 0. the firmware's clock from the board's tick (tick.h): missed ticks are
   *    integrated, a repeated, stalled, backwards or jumping counter advances
   *    it by one period per call and is a tick fault (a controlled stop) */
  const uint8_t tick_ev = twip_tick_advance(&fw->clk, in->tick);
  const uint32_t now = fw->clk.now;
  const uint32_t n_el = fw->clk.elapsed; /* ticks since the last step, 1..SAFE_TICK_GAP */
  /* 0a. the command link: this tick's bytes act as commands issued between the
   *    previous tick and this one; then the GCS heartbeat failsafe */
#if defined(TWIP_HAVE_MAVLINK) /* (built without the link: no GCS, no failsafe) */
  twip_link_poll(fw, now);
  if (fw->link.gcs_seen && twip_supervisor_armed(&fw->sup)) { /* else no failsafe (supervisor.h) */
    const twip_sup_ctx_t x = sup_ctx(fw, now);
    twip_supervisor_gcs_tick(&fw->sup, &x);
  }
#endif
  fw->tick = now;
  fw->have_tick = true;
  fw->n_steps++;
  if (tick_ev != (uint8_t)TWIP_TICK_EV_NONE) {
    const twip_sup_ctx_t x = sup_ctx(fw, now);
    twip_supervisor_tick_fault(&fw->sup, &x, tick_ev); /* TRACK / MANUAL: stop in BALANCE */
  }

  uint32_t flags = 0u;
  twip_status_t first = TWIP_OK;
  const twip_cfg_t *c = &fw->cfg;

  /* 1. IMU → attitude */
  bool imu_good = false;
  if (in->imu_ok != 0u) {
    twip_status_t st = twip_imu_decode(&fw->imu, in->imu_burst, &fw->imu_sample);
    if (st == TWIP_OK) {
      /* the filter integrates the real time since its last good sample */
      uint32_t n_att = fw->att.initialised ? fw->tick - fw->att_tick : 1u;
      n_att = (n_att < 1u) ? 1u : (n_att > TWIP_TICK_GAP_MAX ? TWIP_TICK_GAP_MAX : n_att);
      st = twip_attitude_update_n(&fw->att, &fw->imu_sample, twip_odometry_dv_mps2(&fw->odo),
                                  n_att);
    }
    note(&first, st);
    imu_good = (st == TWIP_OK);
    if (imu_good) {
      fw->att_tick = fw->tick;
    }
    if (imu_good && fw->imu_sample.saturated_mask != 0u) {
      flags |= TWIP_FLAG_IMU_SATURATED;
    }
  }
  cal_step(fw, imu_good);
  if (imu_good) {
    twip_supervisor_imu_tick(&fw->sup, NULL, true); /* (a good read needs no context) */
  } else {
    flags |= TWIP_FLAG_IMU_FAULT;
    fw->n_imu_failures++;
    const twip_sup_ctx_t x = sup_ctx(fw, now);
    twip_supervisor_imu_tick(&fw->sup, &x, false); /* IMU failsafe beyond SAFE_IMU_FAULT_N */
  }
  const float theta = twip_attitude_theta_rad(&fw->att);
  const float theta_rate = twip_attitude_theta_rate_radps(&fw->att);
  const float yaw_rate = twip_attitude_yaw_rate_radps(&fw->att);

  /* 2. encoders → odometry */
  const uint32_t glitches = twip_odometry_glitch_count(&fw->odo);
  note(&first, twip_odometry_update_n(&fw->odo, in->enc_left, in->enc_right, theta, theta_rate,
                                      n_el));
  if (twip_odometry_glitch_count(&fw->odo) != glitches) {
    flags |= TWIP_FLAG_ENC_GLITCH;
  }

  /* 3. UWB ranges → fix (the least-squares fix initialises, confirms, checks
   *    and re-acquires the EKF position; the EKF uses the ranges themselves) */
  bool have_fix = false;
  uint32_t rej_before[TWIP_UWB_N_ANCHORS];
  for (uint32_t i = 0; i < TWIP_UWB_N_ANCHORS; i++) {
    rej_before[i] = fw->uwb.n_rejected[i];
  }
  (void)twip_uwb_set_tag_height(&fw->uwb, c->ctrl.plant.r_m + c->tag_height_m * cosf(theta));
  uwb_cal_step(fw, in, theta);
  float ranges_m[TWIP_UWB_N_ANCHORS]; /* less the offsets measured at the stand */
  for (uint32_t i = 0; i < TWIP_UWB_N_ANCHORS; i++) {
    ranges_m[i] = in->uwb_range_m[i] - fw->uwb_bias_m[i];
  }
  const int urc = twip_uwb_update(&fw->uwb, ranges_m, in->uwb_new_mask, now, &fw->uwb_fix);
  uint8_t range_mask = 0u; /* new ranges the UWB module accepted (finite, in range) */
  if (urc < 0) {
    note(&first, (twip_status_t)urc);
    flags |= TWIP_FLAG_INPUT_ERROR;
  } else {
    have_fix = (urc == 1) && fw->uwb_fix.valid;
    for (uint32_t i = 0; i < TWIP_UWB_N_ANCHORS; i++) {
      if ((in->uwb_new_mask & (1u << i)) == 0u) {
        continue;
      }
      if (fw->uwb.n_rejected[i] != rej_before[i]) {
        flags |= TWIP_FLAG_INPUT_ERROR;
        note(&first, TWIP_ERR_RANGE);
      } else {
        range_mask = (uint8_t)(range_mask | (1u << i));
      }
    }
  }

  /* 4. estimator: predict, then (re)initialise from the fix if needed, else
   *    one scalar update per new range */
  note(&first, twip_estimator_predict_n(&fw->est, theta, theta_rate,
                                        twip_odometry_v_mps(&fw->odo), yaw_rate, n_el));
  bool snapped = false;
  if (have_fix) {
    flags |= TWIP_FLAG_UWB_FIX;
    /* start-up confirmation and the fix check (estimator.h): POS_VALID
     * after EST_INIT_FIXES agreeing fixes */
    snapped = (twip_estimator_uwb_offer_fix(&fw->est, fw->uwb_fix.pos_m[0], fw->uwb_fix.pos_m[1]) ==
               1);
  }
  if (!snapped && fw->est.pos_init) { /* ranges from the first (provisional) fix on */
    for (uint8_t i = 0; i < TWIP_UWB_N_ANCHORS; i++) {
      if ((range_mask & (1u << i)) == 0u) {
        continue;
      }
      const int rrc = twip_estimator_uwb_range(&fw->est, i, ranges_m[i]);
      if (rrc == 0) {
        flags |= TWIP_FLAG_UWB_REJECTED;
      }
    }
  }
  fw->state = fw->est.s;

  /* 5. safety (supervisor.h): tip-over, motor overcurrent, battery, the end
   *    of a brake-to-disarm. The battery voltage and the wheel currents from
   *    the motor-drive module (NaN = no information with a torque-controlled
   *    driver, MOT_DRIVE 0). */
  {
    float vb = NAN, il = NAN, ir = NAN;
    (void)twip_motor_get_power(&fw->mot, &vb, &il, &ir);
    (void)twip_supervisor_set_power(&fw->sup, vb, il, ir);
  }
  {
    const twip_sup_ctx_t x = sup_ctx(fw, now);
    twip_supervisor_tick(&fw->sup, &x);
  }
  const uint8_t mode = twip_supervisor_mode(&fw->sup);
  const bool armed = twip_supervisor_armed(&fw->sup);

  /* 5a. push recovery (recovery.h): its phase for this tick in TRACK; CATCH
   *     gives the balance priority (the controller's recovery setting) */
  uint8_t rcv_phase = (uint8_t)TWIP_RCV_NORMAL;
  if (armed && mode == TWIP_MODE_TRACK) {
    rcv_phase = twip_recovery_update(&fw->rcv, fw->state.theta_rad, fw->state.theta_rate_radps,
                                     fw->state.v_mps - fw->ref.v_mps);
  } else {
    twip_recovery_reset(&fw->rcv);
  }
  {
    const bool want = rcv_phase == (uint8_t)TWIP_RCV_CATCH;
    if (want != (fw->ctrl.rcv_tau_nm > 0.0f)) { /* only on a change of phase */
      (void)twip_control_set_recovery(&fw->ctrl, want ? fw->cfg.rcv.tau_max_nm : 0.0f,
                                      fw->cfg.rcv.speed_loop != 0u);
    }
  }

  /* 5b. the battery reading and the motor drive's achievable torque range at
   *     the wheels' speeds relative to the body: the controller's limits */
  motor_limits(fw, in, theta_rate, armed, &flags);

  /* 6. control */
  twip_control_out_t *co = &fw->ctrl_out;
  twip_status_t cst = TWIP_OK;
  if (armed && mode == TWIP_MODE_BALANCE) {
    float v_d = 0.0f;
    float w_d = 0.0f;
    (void)twip_supervisor_brake_cmd(&fw->sup, &v_d, &w_d); /* then one ramp step */
    cst = twip_control_step_hold(&fw->ctrl, &fw->state, v_d, w_d, co);
  } else if (armed && mode == TWIP_MODE_MANUAL) {
    float v_d = 0.0f;
    float w_d = 0.0f;
    manual_command(fw, now, &v_d, &w_d);
    cst = twip_control_step_hold(&fw->ctrl, &fw->state, v_d, w_d, co);
  } else if (armed && mode == TWIP_MODE_TRACK) {
    /* REJOIN: the clock moves to the path's point nearest the vehicle (from
     * the last tick's reference point; recovery.h) */
    if (rcv_phase == (uint8_t)TWIP_RCV_REJOIN) {
      (void)twip_recovery_rejoin(&fw->rcv, fw->state.x_m - fw->ref.x_m,
                                 fw->state.y_m - fw->ref.y_m, fw->ref.delta_rad, fw->ref.v_mps);
    }
    const float t_traj = traj_clock_s(fw, now);
    fw->traj_t_s = t_traj > 0.0f ? t_traj : 0.0f;
    cst = twip_traj_eval(&fw->traj, fw->traj_t_s, &fw->ref);
    if (cst == TWIP_OK && rcv_phase == (uint8_t)TWIP_RCV_CATCH) {
      /* no position loop: the speed command is the measured speed (balance
       * only) or the reference's (RCV_SPEED 1), the yaw rate's the measured one */
      const float vm = fw->cfg.ctrl.v_d_max_mps, wm = fw->cfg.ctrl.w_d_max_radps;
      const float v = fw->cfg.rcv.speed_loop != 0u ? fw->ref.v_mps : fw->state.v_mps;
      const float w = fw->state.w_radps;
      cst = twip_control_step_hold(&fw->ctrl, &fw->state, twip_clampf(v, -vm, vm),
                                   twip_clampf(w, -wm, wm), co);
    } else if (cst == TWIP_OK) {
      cst = twip_control_step_track(&fw->ctrl, &fw->state, &fw->ref, co);
    }
  } else {
    const twip_control_out_t zero = {0};
    *co = zero;
  }
  note(&first, cst);
  /* 6b. traction control: a slipping wheel's torque backed off (traction.h) */
  float tau_tc[2] = {co->tau_l_nm, co->tau_r_nm};
  if (cst == TWIP_OK && armed && mode != TWIP_MODE_IDLE && imu_good) {
    float wr[2] = {0.0f, 0.0f};
    (void)twip_odometry_get_wheel_rates(&fw->odo, &wr[0], &wr[1]);
    const int trc = twip_traction_update(&fw->tc, fw->att.accel_body_mps2, theta, theta_rate,
                                         fw->att.theta_accel_radps2, yaw_rate, wr,
                                         fw->odo.loop_alpha, fw->odo.loop_beta, tau_tc);
    if (trc == 1) {
      flags |= TWIP_FLAG_WHEEL_SLIP;
    }
  } else {
    twip_traction_reset(&fw->tc);
  }
  if (cst == TWIP_OK) {
    out->tau_left_nm = tau_tc[0];
    out->tau_right_nm = tau_tc[1];
    if (co->saturated) {
      flags |= TWIP_FLAG_TORQUE_SAT;
    }
    /* 6b. the requested torques -> H-bridge duties (none while nothing is commanded) */
    if (armed && mode != TWIP_MODE_IDLE) {
      note(&first, twip_motor_drive(&fw->mot, out->tau_left_nm, out->tau_right_nm,
                                    &out->duty_left, &out->duty_right));
    }
  }

  flags |= twip_supervisor_flags(&fw->sup); /* ARMED, the latches, the failsafes */
  if (fw->att.initialised) {
    flags |= TWIP_FLAG_ATT_VALID;
  }
  if (fw->est.pos_valid) {
    flags |= TWIP_FLAG_POS_VALID;
  }
  if (fw->est.pos_init) {
    flags |= TWIP_FLAG_POS_INIT;
  }
  if (fw->clk.fault != (uint8_t)TWIP_TICK_EV_NONE) {
    flags |= TWIP_FLAG_TICK_FAULT;
  }
  if (first != TWIP_OK) {
    flags |= TWIP_FLAG_INPUT_ERROR;
    fw->n_input_errors++;
  }
  fw->last_flags = flags;
  out->mode = twip_supervisor_mode(&fw->sup);
  out->flags = flags;
  out->status = first;
  /* 7. telemetry of this tick's state */
#if defined(TWIP_HAVE_MAVLINK)
  twip_link_telemetry(fw, now);
#endif
  return first;
}

/* ---- getters ----------------------------------------------------------------- */
uint8_t twip_get_mode(const twip_fw_t *fw)
{
  return (fw != NULL) ? twip_supervisor_mode(&fw->sup) : (uint8_t)TWIP_MODE_IDLE;
}

bool twip_get_armed(const twip_fw_t *fw)
{
  return (fw != NULL) && twip_supervisor_armed(&fw->sup);
}

twip_status_t twip_get_state(const twip_fw_t *fw, twip_state_t *out)
{
  if (fw == NULL || out == NULL) {
    return TWIP_ERR_NULL;
  }
  *out = fw->state;
  return TWIP_OK;
}

twip_status_t twip_get_control(const twip_fw_t *fw, twip_control_out_t *out)
{
  if (fw == NULL || out == NULL) {
    return TWIP_ERR_NULL;
  }
  *out = fw->ctrl_out;
  return TWIP_OK;
}

twip_status_t twip_get_ref(const twip_fw_t *fw, twip_ref_t *out)
{
  if (fw == NULL || out == NULL) {
    return TWIP_ERR_NULL;
  }
  *out = fw->ref;
  return TWIP_OK;
}

twip_status_t twip_get_log(const twip_fw_t *fw, twip_log_t *out)
{
  if (fw == NULL || out == NULL) {
    return TWIP_ERR_NULL;
  }
  out->state = fw->state;
  out->ref = fw->ref;
  out->ctrl = fw->ctrl_out;
  for (uint32_t i = 0u; i < (uint32_t)TWIP_UWB_N_ANCHORS; i++) {
    out->uwb_accepted[i] = fw->uwb.n_accepted[i];
    out->uwb_rejected[i] = fw->uwb.n_rejected[i];
  }
  out->est_range_accepted = fw->est.n_range_accepted;
  out->est_range_gated = fw->est.n_range_gated;
  for (uint32_t i = 0u; i < (uint32_t)TWIP_EST_N_ANCHORS; i++) {
    out->est_anchor_gated[i] = fw->est.anchor[i].n_gated;
  }
  out->tc_events = fw->tc.n_events;
  for (uint32_t i = 0u; i < 2u; i++) {
    out->tc_gain[i] = fw->tc.gain[i];
    out->tc_slip_mps[i] = fw->tc.slip_mps[i];
  }
  return TWIP_OK;
}

twip_status_t twip_get_start_pose(const twip_fw_t *fw, float *x_m, float *y_m, float *delta_rad)
{
  if (fw == NULL) {
    return TWIP_ERR_NULL;
  }
  return twip_traj_start_pose(&fw->traj, x_m, y_m, delta_rad);
}

twip_status_t twip_get_run_time(const twip_fw_t *fw, twip_traj_run_t *out)
{
  if (fw == NULL) {
    return TWIP_ERR_NULL;
  }
  return twip_traj_run_time(&fw->traj, out);
}

uint32_t twip_step_batch(twip_fw_t *fws, const twip_inputs_t *in, twip_outputs_t *out, uint32_t n)
{
  uint32_t n_err = 0u;
  if (fws == NULL || in == NULL || out == NULL) {
    return n;
  }
  for (uint32_t i = 0u; i < n; i++) {
    if (twip_step(&fws[i], &in[i], &out[i]) != TWIP_OK) {
      n_err++;
    }
  }
  return n_err;
}
