/* The motor drive's current loop (motor.c, MOT_DRIVE 2): the current-sense
 * readings' validation and fallback, the zero-offset calibration, the PI
 * correction (convergence with a motor off nominal, anti-windup at the duty
 * limit) and the identification of each motor's Ke. The motor here is the
 * drive's own electrical model with other constants: i = (d_eff V - Ke' w) / R',
 * the duty acting one tick after it is computed and its current read at the
 * end of that tick (MOT_CUR_LAG = 2), through a 0.2 V/A sensor about 1.65 V
 * and the 12-bit ADC (docs/model.md §5.13, the world's channel). */
#include "twip_test.h"

static twip_motor_t mot;

#define DT 0.005f
#define VB 12.0f

typedef struct {
  float ke, r;          /* the motor's true constants */
  float off_v[2];       /* the sensor's zero offsets */
  float w;              /* relative wheel speed, both wheels */
  float i[2];           /* the current now (of the duty two ticks back) */
  float d_pend[2];      /* the duty computed last tick (acts this tick) */
  double ang[2];        /* wheel angle, rad */
  int32_t counts[2];
  float rpc;            /* rad per count */
} bench_t;

static uint16_t vbat_raw(float v)
{
  const twip_motor_cfg_t *c = &twip_motor_cfg_default;
  return (uint16_t)lroundf(v / c->batt_vdiv / c->adc_vref_v * (float)TWIP_MOTOR_ADC_MAX);
}

static uint16_t cur_raw(const bench_t *b, int k)
{
  const twip_motor_cfg_t *c = &twip_motor_cfg_default;
  const float v = c->cur_zero_v + b->off_v[k] + c->cur_gain_v_per_a * b->i[k];
  long r = lroundf(v / c->adc_vref_v * (float)TWIP_MOTOR_ADC_MAX);
  r = r < 0 ? 0 : (r > TWIP_MOTOR_ADC_MAX ? TWIP_MOTOR_ADC_MAX : r);
  return (uint16_t)r;
}

static twip_motor_cfg_t cfg2(float ki, uint8_t adapt)
{
  twip_motor_cfg_t c = twip_motor_cfg_default;
  c.dt_s = DT;
  c.drive = 2u;
  c.cur_ki_v_per_as = ki;
  c.cur_adapt = adapt;
  c.lead_s = 0.0f;  /* the bench's speed is what the drive is told */
  return c;
}

static void bench_init(bench_t *b, float ke_scale, float r_scale)
{
  memset(b, 0, sizeof *b);
  b->ke = ke_scale * twip_motor_cfg_default.ke_vs_per_rad;
  b->r = r_scale * twip_motor_cfg_default.r_ohm;
  b->rpc = 6.2831853f / 1560.0f;
}

/* the current a duty gives (the world's H-bridge: |d| less the dead time) */
static float motor_current(const bench_t *b, float d)
{
  const float dd = twip_motor_cfg_default.duty_dead;
  const float de = d > dd ? d - dd : (d < -dd ? d + dd : 0.0f);
  return (de * VB - b->ke * b->w) / b->r;
}

/* one tick: readings, limits, then (armed) the duties for tau or (disarmed)
 * none; the duty acts next tick and its current is read the tick after.
 * Returns the reading's status. */
static twip_status_t bench_tick(bench_t *b, bool armed, float tau, uint8_t valid,
                                const uint16_t *raw_override, float *duty_out)
{
  const uint16_t raw[2] = {raw_override ? raw_override[0] : cur_raw(b, 0),
                           raw_override ? raw_override[1] : cur_raw(b, 1)};
  assert_int_equal(twip_motor_battery(&mot, vbat_raw(VB), 1u), TWIP_OK);
  const twip_status_t st = twip_motor_current(&mot, raw, valid, !armed, b->counts, b->rpc);
  assert_int_equal(twip_motor_limits(&mot, b->w, b->w, 10.0f), TWIP_OK);
  float d[2] = {0.0f, 0.0f};
  if (armed) {
    assert_int_equal(twip_motor_drive(&mot, tau, tau, &d[0], &d[1]), TWIP_OK);
  }
  if (duty_out != NULL) {
    *duty_out = d[0];
  }
  /* over the next tick: last tick's duty acts; its current is read next call */
  for (int k = 0; k < 2; k++) {
    b->i[k] = motor_current(b, b->d_pend[k]);
    b->d_pend[k] = d[k];
    b->ang[k] += (double)(b->w * DT);
    b->counts[k] = (int32_t)lround(b->ang[k] / (double)b->rpc);
  }
  return st;
}

/* disarmed and still long enough for one calibration window */
static void calibrate(bench_t *b)
{
  const float w = b->w;
  b->w = 0.0f;
  const int n = (int)(mot.cfg.cur_cal_s / DT + 0.5f) + mot.cfg.cur_lag_ticks + 2;
  for (int t = 0; t < n; t++) {
    (void)bench_tick(b, false, 0.0f, 1u, NULL, NULL);
  }
  b->w = w;
}

static float i_request(float tau, float w)
{
  const twip_motor_cfg_t *c = &twip_motor_cfg_default;
  const float f = c->ff_friction * (c->tc_nm * (w > c->w_stick_radps ? 1.0f : w / c->w_stick_radps) +
                                    c->b_nms_per_rad * w);
  return (tau + f) / (c->eta * c->kt_nm_per_a);
}

static void pi_loop_converges_with_a_motor_off_nominal(void **state)
{
  (void)state;
  const float R = twip_motor_cfg_default.r_ohm;
  for (int on = 0; on < 2; on++) {
    /* ki dt = 0.5 R per tick; off: feed-forward only */
    const twip_motor_cfg_t c = cfg2(on ? 0.5f * R / DT : 0.0f, 0u);
    assert_int_equal(twip_motor_init(&mot, &c), TWIP_OK);
    bench_t b;
    bench_init(&b, 0.9f, 0.9f); /* Ke and R 10 % below nominal */
    calibrate(&b);
    assert_int_equal(mot.cur_cal, TWIP_MOTOR_CAL_OK);
    b.w = 10.0f;
    const float tau = 0.3f;
    const float want = i_request(tau, b.w);
    float err_first = 0.0f;
    for (int t = 0; t < 12; t++) {
      assert_int_equal(bench_tick(&b, true, tau, 1u, NULL, NULL), TWIP_OK);
      if (t == 2) {
        err_first = fabsf(b.i[0] - want); /* the first duty's current: feed-forward */
      }
    }
    const float err = fabsf(b.i[0] - want);
    /* feed-forward alone: (R'-R) i and (Ke'-Ke) w uncorrected (0.3 A of 1.3 A) */
    assert_true(err_first > 0.1f * want);
    if (on) {
      assert_true(err < 0.01f * want); /* within 1 % after 12 ticks (60 ms) */
      assert_true(mot.cur_err_ok[0]);
    } else {
      assert_true(err > 0.1f * want);
    }
  }
}

static void pi_loop_does_not_wind_up_at_the_duty_limit(void **state)
{
  (void)state;
  const float R = twip_motor_cfg_default.r_ohm;
  const twip_motor_cfg_t c = cfg2(0.5f * R / DT, 0u);
  assert_int_equal(twip_motor_init(&mot, &c), TWIP_OK);
  bench_t b;
  bench_init(&b, 1.1f, 1.0f); /* a motor whose back-EMF is above nominal: less current */
  calibrate(&b);
  b.w = 25.0f;
  /* 0.6 N m at 25 rad/s is beyond the voltage line: the duty saturates */
  float d = 0.0f;
  for (int t = 0; t < 200; t++) {
    (void)bench_tick(&b, true, 0.6f, 1u, NULL, &d);
  }
  assert_float_equal(d, c.duty_max, 1e-6);
  /* the correction did not grow into the limit while the duty could give no more */
  assert_true(fabsf(mot.cur_int_v[0]) < 0.5f);
  /* a request within reach again: the current follows within a few ticks */
  const float tau = 0.05f;
  const float want = i_request(tau, b.w);
  for (int t = 0; t < 12; t++) {
    (void)bench_tick(&b, true, tau, 1u, NULL, NULL);
  }
  assert_true(fabsf(b.i[0] - want) < 0.02f);
}

static void invalid_reading_falls_back_to_feed_forward(void **state)
{
  (void)state;
  const float R = twip_motor_cfg_default.r_ohm;
  twip_motor_cfg_t c = cfg2(0.5f * R / DT, 0u);
  assert_int_equal(twip_motor_init(&mot, &c), TWIP_OK);
  bench_t b;
  bench_init(&b, 0.9f, 0.9f);
  calibrate(&b);
  b.w = 10.0f;
  for (int t = 0; t < 12; t++) {
    (void)bench_tick(&b, true, 0.3f, 1u, NULL, NULL);
  }
  /* the feed-forward-only duty of this state: a drive-1 module told the same */
  twip_motor_t ff;
  twip_motor_cfg_t c1 = c;
  c1.drive = 1u;
  const uint16_t r_high[2] = {4096u, 4096u}; /* not a 12-bit value */
  const uint16_t r_rail[2] = {0u, 0u};       /* railed: -8.25 A or an open sensor */
  const struct {
    uint8_t valid;
    const uint16_t *raw;
    twip_status_t want;
  } cases[] = {{0u, NULL, TWIP_ERR_UNAVAILABLE},
               {1u, r_high, TWIP_ERR_RANGE},
               {1u, r_rail, TWIP_ERR_INVALID}};
  uint32_t n_inv = mot.n_cur_invalid;
  uint32_t n_fb = mot.n_cur_fallback;
  for (size_t j = 0; j < sizeof cases / sizeof cases[0]; j++) {
    assert_int_equal(twip_motor_init(&ff, &c1), TWIP_OK);
    assert_int_equal(twip_motor_battery(&ff, vbat_raw(VB), 1u), TWIP_OK);
    assert_int_equal(twip_motor_limits(&ff, b.w, b.w, 10.0f), TWIP_OK);
    float fl, fr;
    assert_int_equal(twip_motor_drive(&ff, 0.3f, 0.3f, &fl, &fr), TWIP_OK);
    float d = 0.0f;
    assert_int_equal(bench_tick(&b, true, 0.3f, cases[j].valid, cases[j].raw, &d),
                     cases[j].want);
    float im[2];
    int32_t st[2];
    uint8_t closed[2];
    uint8_t cal;
    uint32_t nfb;
    assert_int_equal(twip_motor_get_current(&mot, im, st, closed, &cal, &nfb), TWIP_OK);
    assert_int_equal(st[0], cases[j].want);
    assert_int_equal(closed[0], 0u);
    assert_true(isnan(im[0]));
    assert_true(twip_isfinite(d));
    assert_float_equal(d, fl, 1e-6); /* exactly the feed-forward: never uncontrolled */
    assert_int_equal(mot.n_cur_invalid, n_inv + 2u);
    assert_int_equal(nfb, n_fb + 2u);
    n_inv = mot.n_cur_invalid;
    n_fb = nfb;
  }
  /* valid again: the loop closes after the lag (the history was driven throughout) */
  assert_int_equal(bench_tick(&b, true, 0.3f, 1u, NULL, NULL), TWIP_OK);
  assert_true(mot.cur_err_ok[0]);
}

static void offset_is_calibrated_while_disarmed(void **state)
{
  (void)state;
  const twip_motor_cfg_t c = cfg2(0.0f, 0u);
  assert_int_equal(twip_motor_init(&mot, &c), TWIP_OK);
  bench_t b;
  bench_init(&b, 1.0f, 1.0f);
  b.off_v[0] = 0.030f;
  b.off_v[1] = -0.015f;
  /* not before a whole window */
  for (int t = 0; t < 20; t++) {
    (void)bench_tick(&b, false, 0.0f, 1u, NULL, NULL);
  }
  assert_int_equal(mot.cur_cal, TWIP_MOTOR_CAL_NONE);
  calibrate(&b);
  assert_int_equal(mot.cur_cal, TWIP_MOTOR_CAL_OK);
  const float lsb = c.adc_vref_v / (float)TWIP_MOTOR_ADC_MAX;
  assert_float_equal(mot.cur_offset_v[0], 0.030f, lsb);
  assert_float_equal(mot.cur_offset_v[1], -0.015f, lsb);
  /* the reading is now zero at zero current, not 0.15 A */
  assert_int_equal(bench_tick(&b, false, 0.0f, 1u, NULL, NULL), TWIP_OK);
  assert_float_equal(mot.cur_meas_a[0], 0.0f, lsb / c.cur_gain_v_per_a);
  /* armed: the calibration does not run, whatever the sensor reads */
  b.off_v[0] = 0.060f;
  for (int t = 0; t < 100; t++) {
    (void)bench_tick(&b, true, 0.0f, 1u, NULL, NULL);
  }
  assert_float_equal(mot.cur_offset_v[0], 0.030f, lsb);

  /* an implausible offset (a broken reference): flagged, and the loop stays open */
  const twip_motor_cfg_t ck = cfg2(0.5f * c.r_ohm / DT, 0u);
  assert_int_equal(twip_motor_init(&mot, &ck), TWIP_OK);
  bench_init(&b, 1.0f, 1.0f);
  b.off_v[0] = 0.2f; /* > MOT_CUR_CAL_MAX 0.1 V */
  calibrate(&b);
  assert_int_equal(mot.cur_cal, TWIP_MOTOR_CAL_IMPLAUSIBLE);
  b.w = 5.0f;
  const uint32_t n0 = mot.n_cur_fallback;
  for (int t = 0; t < 10; t++) {
    (void)bench_tick(&b, true, 0.2f, 1u, NULL, NULL);
    assert_false(mot.cur_err_ok[0]);
  }
  assert_int_equal(mot.n_cur_fallback, n0 + 20u);
}

static void identification_finds_the_motors_ke(void **state)
{
  (void)state;
  const twip_motor_cfg_t c = cfg2(0.0f, 1u);
  assert_int_equal(twip_motor_init(&mot, &c), TWIP_OK);
  bench_t b;
  bench_init(&b, 0.9f, 1.0f);
  calibrate(&b);
  /* a vehicle's excitation: speed and torque vary (10 s) */
  for (int t = 0; t < 2000; t++) {
    const float ph = (float)t * DT;
    b.w = 12.0f * sinf(2.0f * ph) + 4.0f * sinf(7.3f * ph);
    (void)bench_tick(&b, true, 0.2f * sinf(5.1f * ph), 1u, NULL, NULL);
  }
  float r[2], ke[2];
  assert_int_equal(twip_motor_get_ident(&mot, r, ke), TWIP_OK);
  assert_float_equal(ke[0], b.ke, 0.01f * b.ke);
  assert_float_equal(ke[1], b.ke, 0.01f * b.ke);
  assert_float_equal(r[0], c.r_ohm, 0.0f); /* MOT_CUR_ADAPT 1: R stays nominal */
  /* and the feed-forward with it delivers the request at speed (reached over
   * 1 s: a wheel's speed does not step) */
  const float w0 = b.w;
  for (int t = 0; t < 300; t++) {
    b.w = t < 200 ? w0 + (20.0f - w0) * (float)t / 200.0f : 20.0f;
    (void)bench_tick(&b, true, 0.3f, 1u, NULL, NULL);
  }
  const float want = i_request(0.3f, b.w);
  assert_true(fabsf(b.i[0] - want) < 0.02f * want);
  assert_float_equal(mot.id_ke[0], b.ke, 0.01f * b.ke);
  /* the supervisor's overcurrent check gets the measured current */
  float vb, il, ir;
  assert_int_equal(twip_motor_get_power(&mot, &vb, &il, &ir), TWIP_OK);
  assert_float_equal(il, mot.cur_meas_a[0], 0.0f);
}

int main(void)
{
  const struct CMUnitTest tests[] = {
    cmocka_unit_test(pi_loop_converges_with_a_motor_off_nominal),
    cmocka_unit_test(pi_loop_does_not_wind_up_at_the_duty_limit),
    cmocka_unit_test(invalid_reading_falls_back_to_feed_forward),
    cmocka_unit_test(offset_is_calibrated_while_disarmed),
    cmocka_unit_test(identification_finds_the_motors_ke),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
