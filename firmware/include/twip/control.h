/**
 * @file control.h
 * @brief Dual-loop trajectory controller (docs/model.md section 2): an outer
 *        kinematic loop (reference + pose -> v_d, omega_d) and an inner
 *        dynamic loop (balance theta and track v_d, omega_d -> wheel torques).
 *
 * Six combinations inner x outer (docs/model.md section 2): inner TWIP_INNER_P (PID),
 * TWIP_INNER_S (sliding mode with a boundary-layer reaching term, 2.5) or
 * TWIP_INNER_2S (robust adaptive second-order sliding mode, 2.5 + 2.6);
 * outer TWIP_OUTER_D (direct Lyapunov law, 2.2) or TWIP_OUTER_B
 * (backstepping, 2.3). Selected by cfg.inner / cfg.outer (firmware
 * parameters CTRL_INNER, CTRL_OUTER; like every controller parameter they
 * are written only while disarmed, and the write re-initialises, i.e.
 * resets, the controller). The prefilters, clamps, outer-loop anti-windup
 * and torque allocation below are shared by all six.
 *
 * Outer D. v_d = v_r cos e_d + l2 e_x, w_d = w_r + 2 l3 v_r e_y cos(e_d/2) +
 * l4 sin(e_d/2) (the yaw law's form is B's, shared code); V = (e_x^2 +
 * e_y^2)/2 + (2/l3)(1 - cos(e_d/2)) gives V' = -l2 e_x^2 - (l4/l3) sin^2(e_d/2).
 * D has its own gains cfg.d_lambda2..4 (CTRL_D_L2..L4), B uses cfg.lambda1..4
 * and b_w_ey_gain; each set is tuned for its own law (tools/tuning/tune_outer.py).
 * With d_lambda = lambda, lambda1 = 0 and b_w_ey_gain = 0 the two laws coincide.
 *
 * Outer B. Kanayama body-frame errors (docs/model.md section 2.1)
 *     e_x = (x_r - x) cos d + (y_r - y) sin d,  e_y = -(x_r - x) sin d + (y_r - y) cos d,
 *     e_d = wrap(d_r - d),
 * with the error kinematics  e_x' = w e_y - v + v_r cos e_d,
 * e_y' = -w e_x + v_r sin e_d.  Yaw law (same as D):
 *     w_d = w_r + 2 l3 v_r e_y cos(e_d/2) + l4 sin(e_d/2).
 * Speed law: with the virtual error z = e_x - l1 tanh(w_r) e_y, imposing
 * z' = -l2 z gives
 *     v_d = v_r cos e_d + l2 e_x + w e_y + l1 tanh(w_r) w e_x
 *           - l1 tanh(w_r) (v_r sin e_d + l2 e_y) - l1 (1 - tanh^2 w_r) w_r' e_y
 * (derivation: z' = e_x' - l1 (1 - tanh^2 w_r) w_r' e_y - l1 tanh(w_r) e_y',
 * substitute the error kinematics and solve z' = -l2 z for v). The paper's
 * form schedules the coupling on the vehicle's yaw rate w; its derivative w'
 * is not measured, and the stand-in this firmware used before (the w_d
 * prefilter's derivative state) steps with w_d at the release and at hexagon
 * vertices: with l1 = 1 its term alone put up to 2.3 m/s into v_d after the
 * release (the clamp is 1.5) and the realistic circle fell 1.7 s after
 * release. Scheduled on the reference's w_r, the derivative
 * w_r' is known exactly (twip_ref_t.dw_radps2). The remaining w of the error
 * kinematics is evaluated at w = w_r, the yaw rate the inner loop tracks
 * (the measured w carries the yaw wobble and gyro noise into v_d); z' = -l2 z
 * then holds exactly while the vehicle turns at w_r, and the mismatch
 * (w - w_r) (b e_y + l1 tanh(w_r) e_x) is of second order in the errors.
 * The "w e_y" term comes from e_x'; the 3p MATLAB code omits it, so there
 * z' = -l2 z + w e_y. Both are stable (for l1 = 0 the 3p law is the Lyapunov
 * law D, whose V = (e_x^2 + e_y^2)/2 + ... does not need the term). The term
 * is weighted by cfg.b_w_ey_gain: 1 = as derived, 0 = 3p. The gains l1..l4 and
 * the weight are tuned for B (tools/tuning/tune_outer.py, docs/model.md section 2.3).
 * v_d is clamped to +-v_d_max_mps and w_d to +-w_d_max_radps.
 *
 * Inner 2S. Surfaces (docs/model.md section 2.5)
 *     s1 = c1 e_psi + e_w,          e_w = w_d - w,  e_psi = int e_w dt
 *     s2 = c4 (c2 e_s + e_v) + c3 theta + theta_rate,  e_v = v_d - v, e_s = int e_v dt
 * (s1 uses the integral of the yaw-rate error, not the outer loop's heading
 * error: its derivative is exactly e_w, matching the equivalent control's
 * c1 e_w term; it also works in hold/manual modes where there is no heading
 * reference; the outer loop already feeds e_d back through w_d.)
 * The speed part c4 (c2 e_s + e_v) of s2 is clamped to +-c3 theta_cmd_max_rad
 * (on s2 = 0 a speed error then asks for at most theta_cmd_max of lean; with
 * c4/c3 = -0.75 an unclamped 0.9 m/s error would ask for 0.67 rad). While it
 * is clamped, e_s is frozen and the equivalent control uses c4 = 0 (the
 * clamped term has zero derivative).
 * Each channel s' = phi + b u with
 *     phi1 = c1 e_w + w_d' - f1,                      b1 = -g1,  u1 = tau_w
 *     phi2 = c4 (c2 e_v + v_d' - f2) + c3 theta_rate + f3,  b2 = g3 - c4 g2,  u2 = tau_v
 * and u = (w - phi)/b with the adaptive generalized super-twisting term
 *     w = -k1 |s|^1/2 sgn s - k2 s + z,   z' = -k3 sgn s - k4 s,  k3 = 2 eps k1,
 *     k1' = varpi sqrt(gamma/2) sgn(|s| - mu) if k1 > k1_min, else eta;
 *     k1 clamped to [k1_min, k1_max], |z| <= z_max.
 * c4 must be negative (c4 > 0 gives a right-half-plane pole of the sliding
 * dynamics, docs/model.md section 2.5); init also refuses surface gains whose linearised
 * sliding dynamics are not Hurwitz, and c4 so negative that b2 could vanish
 * for |theta| <= pi/2.
 *
 * Inner S. The s1/s2 surfaces, their lean clamp, the integrators e_s, e_psi
 * with their anti-windup and the equivalent control (phi, b) are the 2S
 * ones (same code); the reaching term is w = -K sat(s / phi_bl) with
 * sat(x) = clamp(x, -1, 1), u = (w - phi)/b:
 *     tau_w = [c1 e_w + w_d' - f1 + K1 sat(s1/phi1)] / g1
 *     tau_v = [c4 (c2 e_v + v_d' - f2) + c3 theta_rate + f3 + K2 sat(s2/phi2)] / (c4 g2 - g3)
 * (c4 -> 0 while the speed part is clamped). Outside the layer s' = -K;
 * inside it s' = -(K/phi) s. Gains cfg.s_k1_radps2, s_k2_radps2,
 * s_phi1_radps, s_phi2_radps (CTRL_S_K1/K2/PHI1/PHI2), defaults K1 10,
 * K2 21 rad/s^2, phi1 = phi2 = 0.5 rad/s: the best of a grid over the 3p
 * ranges (K1 5/10/20, K2 21/25/30, phi 0.5/1/2) for the 2S surfaces
 * (tools/tuning/tune_s.py, full SIL, paper profile; costs 3.86-5.09: the
 * layer width matters most, thinner settles faster; K1, K2 hardly matter).
 *
 * Inner P (docs/model.md section 2.4), a cascade: the speed PI commands a lean,
 *     theta_ref = clamp(VKP e_v + VKI e_s, +-theta_cmd_max_rad),
 * the tilt PID tracks it with the derivative on the measured tilt rate,
 *     tau_v = Kp (theta - theta_ref) + Ki int (theta - theta_ref) dt + Kd theta_rate,
 * and the yaw-rate PID, derivative on the measured w (backward difference;
 * 0 on the first tick),
 *     tau_w = WKP e_w + WKI e_psi - WKD dw/dt.
 * e_v, e_w are errors to the prefiltered commands; e_s = int e_v dt and
 * e_psi = int e_w dt share the 2S fields. Integrators: |Ki int e_theta| and
 * |WKI e_psi| <= p_i_max_nm (and e_s, e_psi within e_s_max_m, e_psi_max_rad);
 * each is frozen while its channel's torque is clamped and integrating would
 * push further into the limit; e_s is also frozen while theta_ref is at the
 * lean clamp in the direction it would grow. Same allocation and limits as 2S.
 * Init checks the ranges of the P gains and, for P only, skips the surface
 * conditions (the surfaces are not used).
 * Tuning, default (tools/tuning/lqr_p.py): discrete LQR (ZOH at dt) on the
 * firmware's own model linearised at upright, state (x, v, theta, theta'),
 * Bryson weights (x 0.5 m, v 0.5 m/s, theta 0.05 rad, theta' 1 rad/s,
 * tau_v 1.6 N m). With v_d = 0, e_s = -x and e_v = -v, so the cascade is
 * tau_v = Kp VKI x + Kp VKP v + Kp theta + Kd theta' (+ Ki int): the LQR law
 * tau_v = -K s maps one to one onto Kp = -K_theta, Kd = -K_theta',
 * VKP = K_v/K_theta, VKI = K_x/K_theta, Ki = 0 (the speed PI's integral is the
 * loop's integral action): Kp = 5.224 N m/rad, Kd = 0.3365 N m s/rad,
 * VKP = 0.1659 rad/(m/s), VKI = 0.08119 rad/m. Yaw: the same on (psi, w)
 * (psi 0.1 rad, w 0.5 rad/s): WKP = 0.2044 N m s/rad, WKI = 0.9968 N m/rad,
 * WKD = 0. I_MAX = 0.4 N m. P-D and P-B balance and track every path of the
 * paper world from the 0.2 rad release (docs/results.md).
 * Alternative (tools/tuning/ziegler_nichols.py, as the paper: Ziegler-Nichols on
 * the tilt loop, in the full SIL, paper profile, released from 0.02 rad with
 * the speed PI, the tilt integral and the yaw PID off). Pure P has no oscillatory stability limit here (the
 * loop jumps from decaying to falling between Kp = 2.2 and 2.4 N m/rad), so the
 * experiment uses a small fixed damping KD0 = 0.01 N m s/rad and the upper
 * stability limit set by sampling and estimator lag: Ku = 4.278 N m/rad,
 * Tu = 111.1 ms. Classic ZN: Kp = 0.6 Ku = 2.567 N m/rad, Ti = Tu/2 =
 * 55.5 ms, Td = Tu/8 = 13.9 ms, so Ki = 46.21 N m/(rad s), Kd = 0.03564 N m s/rad.
 * Speed PI: the (VKP, VKI) that makes the slowest mode of the linearised,
 * sampled cascade decay fastest: VKP = 0.001 rad/(m/s), VKI = 2.512 rad/m
 * (slowest mode -0.18 1/s). Yaw: crossover w_u/4 on w' = g1 tau_w:
 * WKP = 0.01433 N m s/rad, WKI = 0.04052 N m/rad (zero at w_c/5), WKD = 0.
 * With these gains (set through CTRL_P_*), released from the paper's
 * 0.2 rad, P-D and P-B fall within 0.28 s on every path (the ZN tilt loop's
 * dominant pair is nearly undamped, the swing exceeds the gyro's 8.7 rad/s
 * range); released from 0.02-0.05 rad, P-B stays up on the circle but its
 * tilt never settles into +-1.5 deg.
 *
 * Derivatives v_d', w_d': v_d and w_d (outer loop outputs, clamped to
 * +-v_d_max_mps / +-w_d_max_radps, or the hold inputs) pass through a
 * critically damped second-order prefilter (bandwidths v_filter_hz,
 * w_filter_hz); the inner loop tracks the filtered commands and uses the
 * filter's own derivative state as v_d', w_d' (a filtered derivative that is
 * consistent with the tracked signal and continuous at command steps). On the
 * first tick after init/reset the filter starts at the measured v (w) with zero
 * derivative.
 *
 * Torques: tau_v, tau_w -> wheels tau_l = (tau_v - tau_w)/2,
 * tau_r = (tau_v + tau_w)/2, each within +-tau_wheel_max_nm. Allocation gives
 * balance priority: tau_v is limited to +-2 tau_max first and tau_w gets the
 * remaining room (2 tau_max - |tau_v|), so both wheels are within the limit
 * and the tilt channel is not distorted by yaw demand; a final per-wheel
 * clamp is kept as a safety net. Anti-windup: while a channel is saturated
 * its integrators (z, e_s or e_psi) are frozen when integrating would push
 * further into saturation, and its k1 does not grow.
 * Outer-loop anti-windup (cfg.outer_aw): the outer law has no integrator, but
 * the command prefilters are its memory: while the wheels cannot deliver
 * (after a push, at a sharp corner) the outer loop's v_d / w_d run away from
 * what the vehicle does, the prefilter follows, and when the torque comes
 * back the inner loop faces a large stored speed error (a lean at
 * theta_cmd_max and a lurch). So while a channel's torque was clamped on the
 * previous tick, a prefilter step that would move v_ref (w_ref) further away
 * from the measured v (w) is not taken: the command is held (its derivative
 * zeroed) and resumes from there once the clamp releases; steps toward the
 * measured value are always taken. The inner integrators e_s / e_psi and the
 * STA z are frozen as described above.
 */
#ifndef TWIP_CONTROL_H
#define TWIP_CONTROL_H
#include "twip/common.h"

/** Inner loop type: P (PID), S (boundary-layer SMC), 2S (2-RASMC). */
typedef enum { TWIP_INNER_P = 0, TWIP_INNER_S = 1, TWIP_INNER_2S = 2 } twip_inner_type_t;

/** Outer loop type: D (direct Lyapunov), B (backstepping). */
typedef enum { TWIP_OUTER_D = 0, TWIP_OUTER_B = 1 } twip_outer_type_t;

/** Adaptive super-twisting gains of one channel (docs/model.md section 2.6). With s in
 *  rad/s: k1 in (rad/s^2)/(rad/s)^1/2, k2 and k4 in 1/s and 1/s^2, k3 = 2 eps k1,
 *  varpi sqrt(gamma/2) and eta are rates of k1 per second, mu in rad/s. */
typedef struct {
  float k1_init;  /**< k1 after init/reset, in [k1_min, k1_max] */
  float k1_min;   /**< lower bound of k1, >= 0 */
  float k1_max;   /**< upper bound of k1, >= k1_min, <= 1e4 */
  float k2;       /**< linear term, >= 0 */
  float k4;       /**< linear integral term, >= 0 */
  float varpi;    /**< adaptation rate varpi, >= 0 */
  float gamma;    /**< adaptation gamma, >= 0 */
  float mu;       /**< boundary-layer width of the adaptation, >= 0 */
  float eps;      /**< k3 = 2 eps k1, >= 0 */
  float eta;      /**< k1 growth rate when at k1_min, >= 0 */
  float z_max;    /**< bound of the STA integrator |z| (rad/s^2), > 0 */
} twip_sta_cfg_t;

/** Controller configuration (all fields validated by twip_control_init). */
typedef struct {
  twip_inner_type_t inner;      /**< TWIP_INNER_P, _S or _2S (default 2S) */
  twip_outer_type_t outer;      /**< TWIP_OUTER_D or _B (default B) */
  float dt_s;                   /**< control period, (0, 0.1] s; default 0.005 */
  twip_plant_params_t plant;    /**< model parameters (f/g terms of docs/model.md section 1.3) */
  float lambda1;                /**< outer B: tanh(w) coupling, [0, 100] */
  float lambda2;                /**< outer: e_x gain, (0, 100] 1/s */
  float lambda3;                /**< outer: e_y gain, (0, 1000] 1/m^2 */
  float lambda4;                /**< outer: heading gain, (0, 100] rad/s */
  float b_w_ey_gain;            /**< weight of the derived w e_y term of the B law, [0, 1]:
                                     1 = as derived (z' = -l2 z exactly), 0 = the 3p code */
  float c1;                     /**< s1 yaw integral gain, (0, 1000] 1/s */
  float c2;                     /**< s2 speed integral gain, (0, 1000] 1/s */
  float c3;                     /**< s2 tilt gain, (0, 1000] 1/s */
  float c4;                     /**< s2 speed weight, < 0 (rad/m) */
  twip_sta_cfg_t sta_w;         /**< yaw channel (s1) super-twisting */
  twip_sta_cfg_t sta_v;         /**< speed-tilt channel (s2) super-twisting */
  float tau_wheel_max_nm;       /**< per-wheel torque limit, (0, 100] N m. Default 0.8:
                                     a Pololu 37D 30:1 12 V gearmotor stalls at 1.37 N m and
                                     still gives ~0.85 N m at 0.5 m/s on r = 0.04 m wheels
                                     (12.5 of 34.6 rad/s free speed) */
  float v_filter_hz;            /**< bandwidth of the v_d command prefilter, (0, 0.5/(2 pi dt)] */
  float w_filter_hz;            /**< bandwidth of the w_d command prefilter, (0, 0.5/(2 pi dt)] */
  float e_s_max_m;              /**< bound of int e_v dt, > 0 */
  float e_psi_max_rad;          /**< bound of int e_w dt, > 0 */
  float v_d_max_mps;            /**< clamp of the outer loop's |v_d|, (0, 10] m/s */
  float w_d_max_radps;          /**< clamp of the outer loop's |w_d|, (0, 50] rad/s */
  float theta_cmd_max_rad;      /**< lean limit: the speed part of s2 is clamped to
                                     +-c3 theta_cmd_max, (0, 1] rad */
  uint8_t outer_aw;             /**< outer-loop anti-windup, 0 off / 1 on (default 1):
                                     while a channel's torque was clamped on the previous
                                     tick, its command prefilter (v_d -> v_ref, w_d -> w_ref)
                                     is not moved further from the measured v / w, and its
                                     derivative is zeroed (see the file comment) */
  /* inner S: boundary-layer reaching term w = -K sat(s / phi) per channel */
  float s_k1_radps2;            /**< S: yaw reaching gain K1, (0, 1e4] rad/s^2 */
  float s_k2_radps2;            /**< S: speed-tilt reaching gain K2, (0, 1e4] rad/s^2 */
  float s_phi1_radps;           /**< S: boundary-layer width of s1, (0, 100] rad/s */
  float s_phi2_radps;           /**< S: boundary-layer width of s2, (0, 100] rad/s */
  /* inner P: tilt PID + speed PI (lean command) + yaw-rate PID */
  float p_kp_nm_per_rad;        /**< P: tilt proportional gain, (0, 100] N m/rad */
  float p_ki_nm_per_rads;       /**< P: tilt integral gain, [0, 1000] N m/(rad s) */
  float p_kd_nms_per_rad;       /**< P: tilt derivative gain (on the measured theta_rate),
                                     [0, 100] N m s/rad */
  float p_vkp_rad_per_mps;      /**< P: speed PI proportional gain (lean per speed error),
                                     [0, 10] rad/(m/s) */
  float p_vki_rad_per_m;        /**< P: speed PI integral gain, [0, 100] rad/m */
  float p_wkp_nms_per_rad;      /**< P: yaw-rate proportional gain, [0, 100] N m/(rad/s) */
  float p_wki_nm_per_rad;       /**< P: yaw-rate integral gain, [0, 1000] N m/rad */
  float p_wkd_nms2_per_rad;     /**< P: yaw-rate derivative gain (on the measured w),
                                     [0, 10] N m/(rad/s^2) */
  float p_i_max_nm;             /**< P: bound of the tilt and yaw I terms |Ki int e|,
                                     (0, 100] N m */
  /* outer D: its own gain set (CTRL_D_L2..L4; lambda2..4 above are B's) */
  float d_lambda2;              /**< outer D: e_x gain, (0, 100] 1/s */
  float d_lambda3;              /**< outer D: e_y gain of its yaw law, (0, 1000] 1/m^2 */
  float d_lambda4;              /**< outer D: heading gain of its yaw law, (0, 100] rad/s */
} twip_control_cfg_t;

/** Tuned default 2S-B configuration (see tools/tuning/tune_2sb.py). */
extern const twip_control_cfg_t twip_control_cfg_default;

/** Controller context (caller owned). Fields are internal state, readable
 *  for diagnostics; change them only through the API. */
typedef struct {
  twip_control_cfg_t cfg;
  /* constants derived from cfg.plant at init */
  float P_kgm2, Q_kg, alpha_kgm2, ml_kgm, ml2_kgm2, m2l2_kg2m2;
  float jc_kgm;                 /**< 2 J_m / r: the rotors' forward-pitch coupling (0: none) */
  /* integrators and adaptation */
  float e_s_m;          /**< int e_v dt */
  float e_psi_rad;      /**< int e_w dt */
  float z_w;            /**< STA integrator, yaw channel */
  float z_v;            /**< STA integrator, speed-tilt channel */
  float k1_w;           /**< adaptive k1, yaw channel */
  float k1_v;           /**< adaptive k1, speed-tilt channel */
  /* command prefilters (critically damped 2nd order) and their derivatives */
  float v_f_mps, dv_f_mps2;
  float w_f_radps, dw_f_radps2;
  int have_prev;        /**< 0 on the first tick after init/reset */
  int sat_v_prev;       /**< speed-tilt channel torque clamped on the last tick */
  int sat_w_prev;       /**< yaw channel torque clamped on the last tick */
  uint32_t n_aw_hold_v; /**< ticks the v_d prefilter was held by the anti-windup */
  uint32_t n_aw_hold_w; /**< ticks the w_d prefilter was held by the anti-windup */
  float p_i_theta_rads; /**< P: int (theta - theta_ref) dt */
  float p_w_prev_radps; /**< P: measured w of the previous tick (yaw D term) */
  int initialised;      /**< 1 after a successful init */
  /* the motor drive's achievable per-wheel torque ranges (twip_control_set_wheel_limits) */
  int wheel_lim_on;     /**< 1: allocate within wheel_lo/hi, 0: within +-tau_wheel_max_nm */
  float wheel_lo_nm[2]; /**< left, right: lowest achievable torque (within +-tau_wheel_max_nm) */
  float wheel_hi_nm[2]; /**< left, right: highest achievable torque */
  float rcv_tau_nm;     /**< > 0: push recovery (twip_control_set_recovery): this torque cap, e_s held */
  int rcv_speed;        /**< push recovery: 1 keeps the speed part of s2 (the lean command), 0 balance only */
} twip_control_t;

/** Output of one control tick. */
typedef struct {
  float tau_l_nm, tau_r_nm;   /**< wheel torques (after limiting) */
  float tau_v_nm, tau_w_nm;   /**< tau_l + tau_r, tau_r - tau_l (after limiting) */
  float v_d_mps, w_d_radps;   /**< desired speed / yaw rate (outer loop or hold input) */
  float v_ref_mps, w_ref_radps; /**< prefiltered v_d, w_d: what the inner loop tracks */
  float dv_d_mps2, dw_d_radps2; /**< derivatives of the prefiltered commands */
  float e_x_m, e_y_m, e_delta_rad; /**< Kanayama errors (0 in hold mode) */
  float s1_radps, s2_radps;   /**< sliding variables (S, 2S; 0 for P) */
  float k1_w, k1_v;           /**< adaptive gains used this tick (2S; 0 for P, S) */
  float z_w, z_v;             /**< STA integrators used this tick (2S; 0 for P, S) */
  bool saturated;             /**< a torque limit was active this tick */
  float theta_ref_rad;        /**< lean asked for by the speed loop: P the clamped speed
                                   PI output; S, 2S -(clamped speed part of s2)/c3 */
} twip_control_out_t;

/** The f/g terms of docs/model.md section 1.3 at a state (omega' = f1 + g1 tau_w,
 *  v' = f2 + g2 tau_v, theta'' = f3 + g3 tau_v). */
typedef struct {
  float f1_radps2, f2_mps2, f3_radps2;
  float g1_radps2_per_nm, g2_mps2_per_nm, g3_radps2_per_nm;
} twip_model_terms_t;

/** Validate cfg, copy it into ctx and reset the integrators. Errors: NULL;
 *  NAN (non-finite field); RANGE (a field outside its documented range,
 *  c4 >= 0, unstable linearised sliding dynamics, b2 could vanish);
 *  INVALID (unknown inner/outer type). The surface conditions (c4 < 0,
 *  Hurwitz, b2) are checked for S and 2S only; every other field's range
 *  always. On error ctx is unchanged. */
twip_status_t twip_control_init(twip_control_t *ctx, const twip_control_cfg_t *cfg);

/** Zero the integrators (e_s, e_psi, z, P's tilt integral), set k1 back to k1_init and restart
 *  the derivative filter. Call on entering BALANCE or TRACK. Errors: NULL, STATE. */
twip_status_t twip_control_reset(twip_control_t *ctx);

/** Push recovery (recovery.h, CATCH): tau_cap_nm > 0 turns it on: the speed
 *  integral e_s is held, and the per-wheel torque cap is tau_cap_nm instead of
 *  tau_wheel_max_nm (the symmetric range, and the clamp of the drive's ranges
 *  given after this call); with speed_loop false the speed part of s2 (S, 2S;
 *  P: the lean command) is 0 as well (balance only), with true it stays (on
 *  the speed error alone). 0 turns it off and clears e_s (the speed loop
 *  restarts from the present speed error). TWIP_ERR_RANGE for a negative or
 *  non-finite cap. */
twip_status_t twip_control_set_recovery(twip_control_t *ctx, float tau_cap_nm, bool speed_loop);

/** The achievable torque range of each wheel for the following ticks (the
 *  motor drive's, motor.h: at speed a gearmotor gives less forward torque
 *  than at rest). on = true: the allocation and every anti-windup use
 *  [lo, hi] per wheel (clipped to +-tau_wheel_max_nm); on = false: the
 *  symmetric +-tau_wheel_max_nm (the default after init). Errors: NULL,
 *  STATE, NAN, RANGE (lo > hi); nothing changes on error. */
twip_status_t twip_control_set_wheel_limits(twip_control_t *ctx, bool on, float lo_l_nm,
                                            float hi_l_nm, float lo_r_nm, float hi_r_nm);

/** One tick of outer + inner loop. Errors: NULL; STATE (not initialised);
 *  NAN (non-finite est or ref: ctx unchanged, *out all zero);
 *  DEGENERATE (numerics gave a non-finite torque: ctx unchanged, *out zero). */
twip_status_t twip_control_step_track(twip_control_t *ctx, const twip_state_t *est,
                                      const twip_ref_t *ref, twip_control_out_t *out);

/** One tick of the inner loop only, tracking v_d, w_d (BALANCE: 0, 0; MANUAL:
 *  a joystick). Kanayama errors are reported as 0. Errors as step_track;
 *  RANGE if |v_d| > 10 m/s or |w_d| > 50 rad/s (ctx unchanged, out zero). */
twip_status_t twip_control_step_hold(twip_control_t *ctx, const twip_state_t *est,
                                     float v_d_mps, float w_d_radps, twip_control_out_t *out);

/** f/g terms at (theta, theta_rate, omega). Errors: NULL, NAN, RANGE (params
 *  not physical). */
twip_status_t twip_control_model_terms(const twip_plant_params_t *plant, float theta_rad,
                                       float theta_rate_radps, float w_radps,
                                       twip_model_terms_t *out);

/** Characteristic polynomial s^3 + a2 s^2 + a1 s + a0 of the linearised
 *  sliding dynamics of (e_s, v, theta) on s2 = 0 (upright, v_d = 0, equivalent
 *  control; docs/model.md section 2.5). The full closed loop with a linear reaching term
 *  s2' = -K s2 has these three poles plus -K. Errors: NULL, NAN, RANGE. */
twip_status_t twip_control_sliding_charpoly(const twip_plant_params_t *plant, float c2, float c3,
                                            float c4, float *a2, float *a1, float *a0);

#endif /* TWIP_CONTROL_H */
