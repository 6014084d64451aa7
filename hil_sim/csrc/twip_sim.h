/* The simulated world's C interface (hil_sim.world, twip_world.c): NOT
 * firmware. It lives in the simulator, in double precision, and is compiled
 * into the pytwip._twip extension beside the firmware so that the world and
 * the firmware it drives are one C library. This header is read verbatim as a
 * cffi cdef: plain declarations only. */

/** Per-vehicle plant constants (twip_sim_vehicle_t.consts, hil_sim.world.plant_consts). */
enum {
  TWIP_SIM_M = 0, TWIP_SIM_L = 1, TWIP_SIM_R = 2, TWIP_SIM_D = 3, TWIP_SIM_G = 4,
  TWIP_SIM_P = 5, TWIP_SIM_Q = 6, TWIP_SIM_ALPHA = 7, TWIP_SIM_PQ = 8, TWIP_SIM_ML = 9,
  TWIP_SIM_ML2 = 10, TWIP_SIM_M2L2 = 11, TWIP_SIM_MODEL = 12, TWIP_SIM_NCONST = 13
};
/** The contact model's constants (twip_sim_vehicle_t.cconsts, hil_sim.world.contact_consts;
 *  docs/model.md section 1.7): body mass, m + 2 M_w, J_delta + 2 D^2 M_w + J_w, J_w,
 *  2 M_w r, the floor's mu, the left and right wheel radii. */
enum {
  TWIP_SIM_C_M = 0, TWIP_SIM_C_Q0 = 1, TWIP_SIM_C_I0 = 2, TWIP_SIM_C_JW = 3, TWIP_SIM_C_MW2R = 4,
  TWIP_SIM_C_MU = 5, TWIP_SIM_C_RL = 6, TWIP_SIM_C_RR = 7, TWIP_SIM_NCCONST = 8
};
/** A wheel's contact mode (twip_sim_vehicle_t.cmode; simcore.h). */
enum { TWIP_SIM_CM_STICK = 0, TWIP_SIM_CM_SLIP_POS = 1, TWIP_SIM_CM_SLIP_NEG = 2,
       TWIP_SIM_CM_OFF = 3 };

/* ======================================================================
 * The world (hil_sim.world): every model outside the firmware for N
 * vehicles, one struct per vehicle (docs/model.md section 5). Python fills
 * the configuration fields (hil_sim.world.World), twip_sim_vehicle_init
 * draws the unit's errors from its seed, then per control tick:
 * twip_sim_world_sense (sensors -> twip_inputs_t[n]), the firmware step,
 * twip_sim_world_act (twip_outputs_t[n] -> actuators -> plant).
 * ====================================================================== */
#define TWIP_SIM_MAX_FAULTS 16
#define TWIP_SIM_MAX_DELAY 100
#define TWIP_SIM_IMU_HIST 8    /* a power of two, > the longest DLPF delay + 1 */
#define TWIP_SIM_N_ANCHORS 4
#define TWIP_SIM_TAG_HIST 32   /* a power of two, > the longest UWB latency in ticks + 1 */

/* fault kinds (hil_sim.faults.FAULT_KINDS; link-loss stays with the rig) */
enum {
  TWIP_SIM_F_UWB_DROPOUT = 1, TWIP_SIM_F_UWB_NLOS = 2, TWIP_SIM_F_PUSH = 3,
  TWIP_SIM_F_IMU_STUCK = 4, TWIP_SIM_F_ENC_GLITCH = 5,
  /* the board's tick counter (docs/firmware.md, "Time: the tick policy") */
  TWIP_SIM_F_TICK_STALL = 20, TWIP_SIM_F_TICK_JUMP = 21
};

typedef struct {
  uint64_t s[4];                 /* xoshiro256** state */
  double spare;                  /* the second normal of the last polar pair */
  int has_spare;
} twip_sim_rng_t;

typedef struct {
  int kind;                      /* TWIP_SIM_F_* */
  double t0_s, t1_s;             /* span faults: active for t0 <= t < t1 */
  int arg;                       /* nlos: anchor; glitch: wheel mask (1 left, 2 right) */
  double value;                  /* nlos bias m, push impulse N s, glitch counts */
  int fired;                     /* instantaneous faults: done */
  double t_fired_s;              /* ... on the tick of this run-clock time */
  double dv_mps, dthd_radps, dps_ns;   /* a push's velocity and momentum jump */
} twip_sim_fault_t;

typedef struct {
  /* ---- plant (docs/model.md section 1.3): state x, y, delta, v, w, theta, theta_rate,
   * phi_l, phi_r, then each wheel's spin rate phi_l_rate, phi_r_rate (section 1.7: a
   * separate state while the wheel slips; (v -+ D w) / r_i while it rolls); consts rows
   * TWIP_SIM_M.. ; acc (v_dot, w_dot, theta_ddot) at the state */
  double state[11];
  double state_tick[11];         /* the state at the last sense (the tick's start) */
  double consts[13];             /* [TWIP_SIM_MODEL]: 0 paper equations, 1 full + contact */
  double acc[3];
  /* ---- wheel-floor contact (section 1.7; plant.model 1 only) */
  double cconsts[8];             /* rows TWIP_SIM_C_M.. */
  int cmode[2];                  /* TWIP_SIM_CM_* per wheel (left, right) */
  double fn_n[4];                /* floor forces at the tick's end: F_l, F_r, N_l, N_r [N] */
  double fric_work_j;            /* friction work while slipping, cumulative [J] */
  long n_slip_events, n_lift_events;   /* a wheel started slipping / lifted off */
  long slip_ticks[2], lift_ticks[2];   /* ticks ending with the wheel slipping / off */
  double max_slip_mps;           /* largest |slip velocity| at a tick's end [m/s] */
  double min_load_n;             /* smallest normal load at a tick's end [N] */
  /* ---- actuators: clamp -> delay_ticks FIFO -> first-order lag (lag_s; 0: none) */
  double tau_max_nm;
  double lag_s;
  int delay_ticks;
  int fifo_head;
  double cmd_nm[2];              /* the command acting over this tick */
  double y_nm[2];                /* motor torques (state of the lag) */
  double applied_nm[2];          /* the torques at the end of the last tick */
  double max_applied_nm;
  long n_saturated;
  /* ---- gearmotor, H-bridge and battery (twip_motor.c; docs/model.md "Gearmotor,
   * H-bridge and battery"). motor_model 0: the ideal torque actuator above (the
   * paper's); 1: the firmware's duty (twip_outputs_t.duty_*, through the same
   * delay_ticks FIFO) -> H-bridge -> battery -> armature current -> shaft torque,
   * evaluated per plant substep from the state at its start (the clamp and lag
   * above are then not used). Index 0 left, 1 right. */
  int motor_model;
  double mot_kt[2];              /* torque constant at the output shaft, N m/A (x kt_scale) */
  double mot_ke[2];              /* back-EMF constant at the output shaft, V s/rad (x kt_scale) */
  double mot_r[2];               /* armature resistance, ohm (x r_scale) */
  double mot_eta;                /* gearbox efficiency */
  double mot_tc_nm, mot_b_nms;   /* gearbox Coulomb and viscous friction at the output */
  double mot_w_stick_radps;      /* the Coulomb friction's stick band */
  double mot_backlash_rad;       /* total free play at the output (a dead zone of +-half) */
  double mot_jm_kgm2;            /* motor side's inertia at the output (rotor x ratio^2) */
  double hb_f_pwm_hz, hb_t_dead_s, hb_duty_min, hb_i_max_a;
  double batt_cells, batt_capacity_ah, batt_r_int_ohm, batt_soc0, batt_i_aux_a;
  double adc_vref_v, adc_vdiv;   /* the board's battery ADC (the firmware's ADC_VREF, BATT_VDIV) */
  double batt_soc;               /* state of charge now, 0..1 */
  double batt_v;                 /* terminal voltage at the last substep */
  double batt_i_a;               /* battery current at the last substep (motors + aux) */
  double duty_cmd[2];            /* the duties acting over this tick (after the delay) */
  double duty_eff[2];            /* after the H-bridge (dead time, minimum duty) */
  double mot_i_a[2];             /* armature currents at the last substep */
  double mot_gap_rad[2];         /* backlash: motor side minus wheel, within +-backlash/2 */
  double mot_wm_radps[2];        /* motor side's speed at the output (= the wheel's when engaged) */
  int mot_engaged[2];            /* 1: the gap is closed and the torque passes */
  double max_i_a, min_batt_v, max_wheel_radps, charge_used_as, max_abs_duty;
  long n_i_limited;              /* substep-wheels the driver's current limit clipped */
  long n_engage;                 /* backlash gap closures (impacts) */
  int mot_rotor_in_plant;        /* 1: the rotor's J_m turns with its wheel in the plant while
                                    the gear train is engaged (docs/model.md section 1.8) */
  double mot_imp_nms[2];         /* a closure's momentum still to pass, N m s (rotor_in_plant) */
  double mot_imp_nm[2];          /* the impact torque on the wheel over the last substep, N m */
  double fifo_duty[TWIP_SIM_MAX_DELAY][2];
  /* ---- motor current sensing (twip_motor.c, docs/model.md §5.13): per motor a
   * shunt and a current-sense amplifier referenced to mid-rail, read by the
   * board's 12-bit ADC (reference adc_vref_v) synchronously with the PWM. Index
   * 0 left, 1 right; the unit's errors drawn at init from stream 6. */
  double is_gain_v_per_a;        /* nominal gain, shunt x amplifier */
  double is_zero_v;              /* nominal output at 0 A */
  double is_gain_err_max;        /* each channel's gain error ~ U(-max, max) */
  double is_offset_max_v;        /* each channel's offset ~ U(-max, max) */
  double is_noise_lsb;           /* white noise at the ADC, rms LSB */
  double is_gain_err[2];         /* drawn */
  double is_offset_v[2];         /* drawn */
  twip_sim_rng_t rng_isense;     /* stream 6: the draws above, then the noise */
  /* ---- IMU (MPU-6050 signal model; imu_real 0: exact, the paper world's) */
  int imu_real;
  double h_imu_m;
  double lsb_per_unit[6];        /* accel LSB per m/s^2 (x3), gyro LSB per rad/s (x3) */
  int16_t temp_raw;
  double gyro_bias_sigma_dps, accel_offset_sigma_mg[3], scale_sigma, cross_sigma;
  double offset[6];              /* accel zero-g offset m/s^2, gyro ZRO rad/s (drawn) */
  double matrix[2][9];           /* accel, gyro: I + diag(scale) + cross (drawn) */
  double filt_alpha[6];          /* DLPF: y += alpha (x_delayed - y) at 1 kHz */
  double filt_delay_smp[6];      /* DLPF: pure delay in 1 kHz samples */
  double noise_sigma[6];         /* stationary sigma of the band-limited noise */
  double noise_a[6];             /* its AR(1) coefficient over one tick */
  double noise_b[6];             /* the innovation's sigma, sigma sqrt(1 - a^2) */
  int smplrt_div;                /* data registers update every 1 + div samples */
  int imu_init;
  long imu_sample;               /* 1 kHz sample counter */
  int hist_head;
  double filt[6];
  double x_prev[6];
  double noise[6];
  double emitted[6];             /* the last register sample (physical units) */
  uint8_t burst[14];
  /* time-correlated and geometric IMU errors (docs/model.md section 5.11): gyro bias
   * random walk, vibration with wheel speed, mount misalignment, read-time jitter */
  double gyro_rw_step;           /* the walk's step sigma, rad/s (K sqrt(rw_every dt)) */
  int rw_every, rw_count;        /* the walk steps every rw_every ticks */
  double vib_accel_k;            /* accel line amplitude per rad/s of wheel speed, m/s^2 */
  double vib_gyro_k;             /* gyro line amplitude per rad/s of wheel speed, rad/s */
  double vib_h2;                 /* the second harmonic's amplitude / the first's */
  double misalign_sigma_rad;     /* mount misalignment per axis ~ N(0, s), clipped 3 s */
  double jitter_max_s;           /* read-time offset ~ U(-j, j) */
  double misalign_rad[3];        /* drawn: roll, pitch, yaw of the sensor frame */
  double gyro_rw[3];             /* the random-walk part of the gyro bias, rad/s */
  double wheel_psi_prev[2];      /* wheel angle relative to the body at the last tick */
  double emitted_slope[6];       /* the filter's slope at the emitted sample, per s */
  double jitter_s;               /* this tick's read-time offset */
  int vib_init;
  /* ---- encoders */
  double cpr;
  double glitch_counts;
  long n_glitches;
  /* ---- UWB (two-way ranging): anchors, tag height, error model */
  double anchor_m[TWIP_SIM_N_ANCHORS][3];
  double h_tag_m;
  int uwb_real;
  double sigma_m, bias_max_m, sig_bias_m, sig_ref_m, nlos_p, nlos_len, nlos_mean_m,
      outlier_p, outlier_m, dropout_p;
  int period_ticks;
  int phase_ticks[TWIP_SIM_N_ANCHORS];
  double bias_m[TWIP_SIM_N_ANCHORS];  /* drawn */
  int nlos_on[TWIP_SIM_N_ANCHORS];
  double range_m[TWIP_SIM_N_ANCHORS];  /* the latest range per anchor */
  uint8_t new_mask, corrupt_mask;
  long st_ranges, st_dropped, st_fault_dropped, st_nlos, st_outliers, st_fault_biased;
  /* time-correlated and geometric UWB errors (docs/model.md section 5.11) */
  double gm_sigma_m;             /* per-anchor Gauss-Markov bias: stationary sigma */
  double gm_a;                   /* its AR(1) coefficient over one ranging period */
  double latency_ticks;          /* a range reports the geometry this many ticks back */
  double survey_sigma_m;         /* anchor survey error per axis ~ N(0, s) */
  double body_radius_m, body_top_m, body_back_m;  /* the body's shadow cylinder */
  double shadow_mean_m;          /* shadowed: extra path ~ Exp(mean), positive */
  double shadow_drop_p;          /* shadowed: probability the range is missing */
  double gm_bias_m[TWIP_SIM_N_ANCHORS];      /* the Gauss-Markov state */
  double survey_m[TWIP_SIM_N_ANCHORS][3];    /* drawn: true anchor - surveyed anchor */
  int shadow_on[TWIP_SIM_N_ANCHORS];         /* the last range's shadowing */
  int pose_head, pose_init;
  long st_shadowed, st_shadow_dropped;
  /* ---- floor bumps: Poisson rate bump_rate_hz, impulse N(0, bump_sigma_ns) at the CoM */
  double bump_rate_hz, bump_sigma_ns;
  long n_bumps;
  /* ---- faults */
  int n_faults;
  twip_sim_fault_t fault[TWIP_SIM_MAX_FAULTS];
  /* ---- the board's tick counter: tick0 + the rig's tick + the tick-jumps fired;
   * a tick-stall holds the value it had when the stall began */
  uint32_t tick0;                /* the counter at the rig's tick 0 (pytwip sil --start-tick) */
  uint32_t tick_offset;          /* the tick-jump faults fired so far, modulo 2^32 */
  uint32_t tick_held;            /* a tick-stall's frozen value */
  int tick_holding;
  /* ---- random streams: unit draws, IMU noise, UWB, bumps */
  twip_sim_rng_t rng_unit, rng_imu, rng_uwb, rng_bump;
  twip_sim_rng_t rng_uwb_tc, rng_imu_tc;     /* streams 4, 5: section 5.11's UWB, IMU draws */
  /* ---- the long buffers last: the IMU's 1 kHz input history, the actuators' delay line */
  double hist[TWIP_SIM_IMU_HIST][6];
  double fifo[TWIP_SIM_MAX_DELAY][2];
  double pose_hist[TWIP_SIM_TAG_HIST][4];    /* x, y, delta, theta at each tick's start */
} twip_sim_vehicle_t;

/* uniform [0, 1) and standard normal draws (for tests) */
void twip_sim_rng_seed(twip_sim_rng_t *r, uint64_t seed, uint64_t stream);
double twip_sim_rng_uniform(twip_sim_rng_t *r);
double twip_sim_rng_normal(twip_sim_rng_t *r);

/* Seed the streams and draw the unit's errors (IMU offsets, scale and
 * cross-axis with the sigmas set, UWB anchor biases); zeroes the run state.
 * Call after the configuration fields are set. */
void twip_sim_vehicle_init(twip_sim_vehicle_t *v, uint64_t seed);

/* The sensors of n vehicles at tick `tick` (the state and accelerations of
 * each vehicle now) into in[0..n-1]; t_run_s: the run clock (NaN before
 * release: no fault acts). */
void twip_sim_world_sense(twip_sim_vehicle_t *v, unsigned int n, uint32_t tick, double t_run_s,
                          double dt_s, twip_inputs_t *in);

/* The firmware's torques of this tick through the actuators, the pushes
 * and bumps due, and the plant over the tick (substeps steps of h_s;
 * lag_exact: the motor lag solved at the RK4 stage times, else stepped
 * per substep and held). released 0: the rig holds the vehicles (nothing
 * moves, accelerations stay 0). Returns how many vehicles are past
 * |theta| > fell_rad after the tick (the rig's fall detection). */
unsigned int twip_sim_world_act(twip_sim_vehicle_t *v, unsigned int n, const twip_outputs_t *out,
                                int released, double t_run_s, double dt_s, unsigned int substeps,
                                double h_s, int lag_exact, double fell_rad);

/* ---- gearmotor, H-bridge and battery (twip_motor.c), for the world and tests */
/* the battery's open-circuit voltage per cell at state of charge soc (0..1), V */
double twip_sim_batt_ocv_cell(double soc);
/* one motor's shaft torque at the output (N m) from the H-bridge's effective duty,
 * the bus voltage and the motor side's speed relative to the body (rad/s);
 * *current_a: the armature current after the driver's limit (may be NULL) */
double twip_sim_motor_torque(const twip_sim_vehicle_t *v, int wheel, double duty_eff,
                             double v_bus, double w_m_radps, double *current_a);
/* the H-bridge: commanded duty -> effective duty (clamp to +-1, minimum duty,
 * dead time f_pwm t_dead) */
double twip_sim_hbridge(const twip_sim_vehicle_t *v, double duty);
/* one substep of both motors and the battery: the wheel torques transmitted
 * (tau[2], after backlash) over a step of h_s from the vehicle's state now */
void twip_sim_motor_step(twip_sim_vehicle_t *v, double h_s, double *tau);
/* the battery ADC's conversion of the terminal voltage now (12 bit) */
uint16_t twip_sim_adc_vbat(const twip_sim_vehicle_t *v);
/* the current-sense conversion of motor `wheel` for an armature current i_a
 * (its gain and offset errors, the noise sample z in LSB, rounding and the
 * 0..4095 rails); twip_sim_isense_draw: the unit's errors from stream 6 */
uint16_t twip_sim_adc_isense(const twip_sim_vehicle_t *v, int wheel, double i_a, double z_lsb);
void twip_sim_isense_draw(twip_sim_vehicle_t *v, uint64_t seed);
/* the wheel's speed relative to the body (the motor's), rad/s, of wheel 0/1 */
double twip_sim_wheel_rel_radps(const twip_sim_vehicle_t *v, int wheel);
/* the torques on the wheels, over the substep of h_s after a gap closure, that
 * pass its impact momentum (motor.rotor_in_plant; docs/model.md section 1.8):
 * imp_nm[2] (0 without a closure) */
void twip_sim_motor_impact(twip_sim_vehicle_t *v, double h_s, double *imp_nm);
/* reset the motor/battery run state (twip_sim_vehicle_init calls it) */
void twip_sim_motor_init(twip_sim_vehicle_t *v);
/* the contact model's accelerations (v_dot, w_dot, theta_ddot, phi_l_ddot,
 * phi_r_ddot) and floor forces (F_l, F_r, N_l, N_r) of vehicle v at x = (v, w,
 * theta, theta_rate, phi_l_rate, phi_r_rate) with the wheel torques tl, tr and
 * the contact modes mode[2] (0 roll, 1/2 slip +/-, 3 off), with its rotors in
 * the plant as its gear trains are engaged now (docs/model.md section 1.8; for
 * tests). Returns 0 when the full model is not in use, else as
 * twip_sim_acc_contact. */
int twip_sim_contact_acc(const twip_sim_vehicle_t *v, const double *x, double tl, double tr,
                         const int *mode, double *acc, double *fn);

/* The raw values a run can log, one double each (hil_sim.rig.RAW_FIELDS names them
 * in this order): the state at the tick's start, its wrapped heading, the applied
 * torques and the UWB masks, (last) each wheel's slip velocity at the tick's start,
 * its normal load at the tick's end and the contact bits (1, 2: left, right
 * slipping; 4, 8: left, right off the floor) and the firmware's traction control
 * (slips detected, torque gains, slip velocity estimates), the firmware's estimate
 * (x, y NaN before its first fix: TWIP_FLAG_POS_INIT), reference (NaN unless
 * released and in TRACK), controller output, torques, mode, flags and counters
 * (twip_get_log, twip_outputs_t). */
enum {
  TWIP_SIM_LOG_X_M = 0,
  TWIP_SIM_LOG_Y_M = 1,
  TWIP_SIM_LOG_DELTA_RAW_RAD = 2,
  TWIP_SIM_LOG_V_MPS = 3,
  TWIP_SIM_LOG_W_RADPS = 4,
  TWIP_SIM_LOG_THETA_RAD = 5,
  TWIP_SIM_LOG_THETA_RATE_RADPS = 6,
  TWIP_SIM_LOG_PHI_L_RAD = 7,
  TWIP_SIM_LOG_PHI_R_RAD = 8,
  TWIP_SIM_LOG_DELTA_RAD = 9,
  TWIP_SIM_LOG_TAU_L_APPLIED_NM = 10,
  TWIP_SIM_LOG_TAU_R_APPLIED_NM = 11,
  TWIP_SIM_LOG_UWB_NEW_MASK = 12,
  TWIP_SIM_LOG_UWB_CORRUPT_MASK = 13,
  TWIP_SIM_LOG_EST_X_M = 14,
  TWIP_SIM_LOG_EST_Y_M = 15,
  TWIP_SIM_LOG_EST_DELTA_RAD = 16,
  TWIP_SIM_LOG_EST_V_MPS = 17,
  TWIP_SIM_LOG_EST_W_RADPS = 18,
  TWIP_SIM_LOG_EST_THETA_RAD = 19,
  TWIP_SIM_LOG_EST_THETA_RATE_RADPS = 20,
  TWIP_SIM_LOG_REF_X_M = 21,
  TWIP_SIM_LOG_REF_Y_M = 22,
  TWIP_SIM_LOG_REF_DELTA_RAD = 23,
  TWIP_SIM_LOG_REF_V_MPS = 24,
  TWIP_SIM_LOG_REF_W_RADPS = 25,
  TWIP_SIM_LOG_S1 = 26,
  TWIP_SIM_LOG_S2 = 27,
  TWIP_SIM_LOG_V_D_MPS = 28,
  TWIP_SIM_LOG_W_D_RADPS = 29,
  TWIP_SIM_LOG_TAU_L_NM = 30,
  TWIP_SIM_LOG_TAU_R_NM = 31,
  TWIP_SIM_LOG_MODE = 32,
  TWIP_SIM_LOG_FLAGS = 33,
  TWIP_SIM_LOG_FW_UWB_ACCEPTED = 34,
  TWIP_SIM_LOG_FW_UWB_REJECTED = 35,
  TWIP_SIM_LOG_FW_RANGE_ACCEPTED = 36,
  TWIP_SIM_LOG_FW_RANGE_GATED = 37,
  TWIP_SIM_LOG_GATED0 = 38,
  TWIP_SIM_LOG_GATED1 = 39,
  TWIP_SIM_LOG_GATED2 = 40,
  TWIP_SIM_LOG_GATED3 = 41,
  TWIP_SIM_LOG_SLIP_L_MPS = 42,
  TWIP_SIM_LOG_SLIP_R_MPS = 43,
  TWIP_SIM_LOG_LOAD_L_N = 44,
  TWIP_SIM_LOG_LOAD_R_N = 45,
  TWIP_SIM_LOG_CONTACT = 46,
  TWIP_SIM_LOG_FW_TC_EVENTS = 47,
  TWIP_SIM_LOG_FW_TC_GAIN_L = 48,
  TWIP_SIM_LOG_FW_TC_GAIN_R = 49,
  TWIP_SIM_LOG_FW_TC_SLIP_L_MPS = 50,
  TWIP_SIM_LOG_FW_TC_SLIP_R_MPS = 51,
  TWIP_SIM_LOG_DUTY_L = 52,
  TWIP_SIM_LOG_DUTY_R = 53,
  TWIP_SIM_LOG_I_L_A = 54,
  TWIP_SIM_LOG_I_R_A = 55,
  TWIP_SIM_LOG_VBATT_V = 56,
  TWIP_SIM_LOG_NFIELDS = 57
};

/* Per vehicle i the nf raw values fields[0..nf-1] (TWIP_SIM_LOG_*) of this tick
 * into dst[(j * nf + m) * n + i] for field m (this tick's sample j of a
 * buffer; each field's row of n vehicles contiguous); call after
 * twip_sim_world_act. released: the rig has released the vehicles (the
 * reference is logged only then). */
void twip_sim_log_rows(const twip_sim_vehicle_t *v, const twip_fw_t *fws,
                       const twip_outputs_t *out, unsigned int n, int released,
                       const int32_t *fields, unsigned int nf, double *dst,
                       unsigned int j);
