/* The motor-drive module (motor.c): the battery ADC's validation and fallback,
 * the torque -> duty inverse of the nominal motor model, the achievable torque
 * range along the torque-speed line, and the controller's allocation within
 * that range (control.c, twip_control_set_wheel_limits). */
#include "twip_test.h"

static twip_motor_t mot;

static twip_motor_cfg_t cfg_at(float dt)
{
  twip_motor_cfg_t c = twip_motor_cfg_default;
  c.dt_s = dt;
  c.bemf_comp = 1.0f; /* the exact inverse of the model (partial compensation: its own test) */
  return c;
}

/* raw ADC counts of a battery voltage (the default divider and reference) */
static uint16_t raw_of(float v)
{
  const float x = v / twip_motor_cfg_default.batt_vdiv / twip_motor_cfg_default.adc_vref_v *
                  (float)TWIP_MOTOR_ADC_MAX;
  return (uint16_t)lroundf(x);
}

static void adc_is_validated_with_fallback(void **state)
{
  (void)state;
  const twip_motor_cfg_t c = cfg_at(0.005f);
  assert_int_equal(twip_motor_init(&mot, &c), TWIP_OK);
  /* before any reading: the nominal voltage */
  assert_float_equal(twip_motor_vbat_v(&mot), c.vbat_nom_v, 1e-6);
  assert_int_equal(twip_motor_battery(&mot, raw_of(12.0f), 1u), TWIP_OK);
  assert_float_equal(twip_motor_vbat_v(&mot), 12.0f, 0.01);
  /* flag off, a value beyond 12 bit, an implausible voltage (divider open) */
  assert_int_equal(twip_motor_battery(&mot, raw_of(12.0f), 0u), TWIP_ERR_UNAVAILABLE);
  assert_float_equal(twip_motor_vbat_v(&mot), c.vbat_nom_v, 1e-6);
  assert_int_equal(twip_motor_battery(&mot, 4096u, 1u), TWIP_ERR_RANGE);
  assert_int_equal(twip_motor_battery(&mot, 0u, 1u), TWIP_ERR_INVALID);
  assert_int_equal(twip_motor_battery(&mot, raw_of(c.vbat_max_v + 0.5f), 1u), TWIP_ERR_INVALID);
  assert_int_equal(twip_motor_adc_invalid_count(&mot), 4u);
  assert_float_equal(twip_motor_vbat_v(&mot), c.vbat_nom_v, 1e-6);
  /* a valid reading after invalid ones restarts the filter at it */
  assert_int_equal(twip_motor_battery(&mot, raw_of(10.5f), 1u), TWIP_OK);
  assert_float_equal(twip_motor_vbat_v(&mot), 10.5f, 0.01);
  /* then low-passed: one tick of a step moves dt/(tau+dt) of the way */
  assert_int_equal(twip_motor_battery(&mot, raw_of(11.5f), 1u), TWIP_OK);
  const float k = c.dt_s / (c.vbat_tau_s + c.dt_s);
  assert_float_equal(twip_motor_vbat_v(&mot), 10.5f + k * 1.0f, 0.01);
}

static void bad_config_is_refused(void **state)
{
  (void)state;
  twip_motor_cfg_t c = cfg_at(0.005f);
  c.r_ohm = 0.0f;
  assert_int_equal(twip_motor_init(&mot, &c), TWIP_ERR_RANGE);
  c = cfg_at(0.005f);
  c.vbat_nom_v = 20.0f; /* above vbat_max_v */
  assert_int_equal(twip_motor_init(&mot, &c), TWIP_ERR_RANGE);
  c = cfg_at(0.005f);
  c.kt_nm_per_a = NAN;
  assert_int_equal(twip_motor_init(&mot, &c), TWIP_ERR_NAN);
  assert_int_equal(twip_motor_init(NULL, &c), TWIP_ERR_NULL);
}

/* The nominal motor (the defaults), evaluated forward: the shaft torque a duty
 * gives at speed w from the bus voltage vb, through the same dead time. */
static float forward_torque(const twip_motor_cfg_t *c, float duty, float vb, float w)
{
  float d = fabsf(duty) - c->duty_dead;
  d = d > 0.0f ? (duty > 0.0f ? d : -d) : 0.0f;
  float i = (d * vb - c->ke_vs_per_rad * w) / c->r_ohm;
  i = i > c->i_max_a ? c->i_max_a : (i < -c->i_max_a ? -c->i_max_a : i);
  const float sgn = w > 0.0f ? 1.0f : -1.0f;
  return c->eta * c->kt_nm_per_a * i - c->tc_nm * sgn - c->b_nms_per_rad * w;
}

static void duty_inverts_the_motor_model(void **state)
{
  (void)state;
  const twip_motor_cfg_t c = cfg_at(0.005f);
  assert_int_equal(twip_motor_init(&mot, &c), TWIP_OK);
  assert_int_equal(twip_motor_battery(&mot, raw_of(12.0f), 1u), TWIP_OK);
  const float vb = twip_motor_vbat_v(&mot);
  static const float ws[] = {-20.0f, -5.0f, 3.0f, 12.0f, 25.0f};
  static const float taus[] = {-0.6f, -0.2f, 0.05f, 0.3f, 0.6f};
  for (size_t a = 0; a < sizeof ws / sizeof ws[0]; a++) {
    for (size_t b = 0; b < sizeof taus / sizeof taus[0]; b++) {
      const twip_status_t st0 = twip_motor_init(&mot, &c); /* no speed history: no lead */
      assert_int_equal(st0, TWIP_OK);
      assert_int_equal(twip_motor_battery(&mot, raw_of(12.0f), 1u), TWIP_OK);
      assert_int_equal(twip_motor_limits(&mot, ws[a], ws[a], 0.8f), TWIP_OK);
      float lo_l, hi_l, lo_r, hi_r;
      assert_int_equal(twip_motor_get_limits(&mot, &lo_l, &hi_l, &lo_r, &hi_r), TWIP_OK);
      if (taus[b] < lo_l || taus[b] > hi_l) {
        continue; /* not achievable at this speed */
      }
      float dl, dr;
      assert_int_equal(twip_motor_drive(&mot, taus[b], taus[b], &dl, &dr), TWIP_OK);
      assert_float_equal(dl, dr, 0.0);
      assert_float_equal(forward_torque(&c, dl, vb, ws[a]), taus[b], 2e-3);
      float al, ar;
      assert_int_equal(twip_motor_get_achieved(&mot, &al, &ar), TWIP_OK);
      assert_float_equal(al, taus[b], 2e-3);
    }
  }
}

static void partial_bemf_compensation_leaves_damping(void **state)
{
  /* MOT_BEMF_COMP k < 1 (default 1): the duty compensates k Ke w, so the model's
   * torque is the request less eta Kt (1 - k) Ke w / R, a damping the motor keeps
   * whatever its Ke spread (docs/model.md §5.13) */
  (void)state;
  twip_motor_cfg_t c = twip_motor_cfg_default;
  c.dt_s = 0.005f;
  assert_float_equal(c.bemf_comp, 1.0f, 0.0);
  c.bemf_comp = 0.85f;
  static const float ws[] = {-20.0f, 5.0f, 15.0f};
  for (size_t a = 0; a < sizeof ws / sizeof ws[0]; a++) {
    assert_int_equal(twip_motor_init(&mot, &c), TWIP_OK);
    assert_int_equal(twip_motor_battery(&mot, raw_of(12.0f), 1u), TWIP_OK);
    const float vb = twip_motor_vbat_v(&mot);
    assert_int_equal(twip_motor_limits(&mot, ws[a], ws[a], 0.8f), TWIP_OK);
    float dl, dr;
    assert_int_equal(twip_motor_drive(&mot, 0.1f, 0.1f, &dl, &dr), TWIP_OK);
    const float damp = c.eta * c.kt_nm_per_a * (1.0f - c.bemf_comp) * c.ke_vs_per_rad * ws[a] /
                       c.r_ohm;
    assert_float_equal(forward_torque(&c, dl, vb, ws[a]), 0.1f - damp, 2e-3);
    float al, ar;
    assert_int_equal(twip_motor_get_achieved(&mot, &al, &ar), TWIP_OK);
    assert_float_equal(al, 0.1f - damp, 2e-3);
  }
  c.bemf_comp = 1.5f; /* out of [0, 1]: refused */
  assert_int_equal(twip_motor_init(&mot, &c), TWIP_ERR_RANGE);
}

static void limits_follow_the_torque_speed_line(void **state)
{
  (void)state;
  const twip_motor_cfg_t c = cfg_at(0.005f);
  float lo_l, hi_l, lo_r, hi_r;
  float prev_hi = 1e9f;
  for (float w = 0.0f; w <= 40.0f; w += 2.0f) {
    assert_int_equal(twip_motor_init(&mot, &c), TWIP_OK);
    assert_int_equal(twip_motor_battery(&mot, raw_of(12.0f), 1u), TWIP_OK);
    assert_int_equal(twip_motor_limits(&mot, w, -w, 10.0f), TWIP_OK);
    assert_int_equal(twip_motor_get_limits(&mot, &lo_l, &hi_l, &lo_r, &hi_r), TWIP_OK);
    /* forward: the current limit, then the voltage line; falls with speed */
    assert_true(hi_l <= prev_hi + 1e-6f);
    prev_hi = hi_l;
    assert_true(lo_l <= hi_l);
    /* the mirror image for the wheel turning backwards */
    assert_float_equal(lo_r, -hi_l, 1e-5);
    assert_float_equal(hi_r, -lo_l, 1e-5);
  }
  /* at the no-load speed of (duty_max - dead) x 12 V the forward range is used up */
  const float w0 = (c.duty_max - c.duty_dead) * 12.0f / c.ke_vs_per_rad;
  assert_int_equal(twip_motor_init(&mot, &c), TWIP_OK);
  assert_int_equal(twip_motor_battery(&mot, raw_of(12.0f), 1u), TWIP_OK);
  assert_int_equal(twip_motor_limits(&mot, w0, 0.0f, 10.0f), TWIP_OK);
  assert_int_equal(twip_motor_get_limits(&mot, &lo_l, &hi_l, &lo_r, &hi_r), TWIP_OK);
  assert_true(hi_l < 0.0f && hi_l > -0.1f); /* only the friction is left: braking */
  assert_float_equal(hi_r, c.eta * c.kt_nm_per_a * c.i_max_a, 1e-5); /* at rest: i_max */
  /* at rest: the current limit, within the controller's cap */
  assert_int_equal(twip_motor_limits(&mot, 0.0f, 0.0f, 0.8f), TWIP_OK);
  assert_int_equal(twip_motor_get_limits(&mot, &lo_l, &hi_l, &lo_r, &hi_r), TWIP_OK);
  assert_float_equal(hi_l, 0.8f, 1e-6);
  assert_float_equal(lo_l, -0.8f, 1e-6);
  /* torque drive: the cap, whatever the speed */
  twip_motor_cfg_t t = c;
  t.drive = 0u;
  assert_int_equal(twip_motor_init(&mot, &t), TWIP_OK);
  assert_int_equal(twip_motor_limits(&mot, 30.0f, 30.0f, 0.8f), TWIP_OK);
  assert_int_equal(twip_motor_get_limits(&mot, &lo_l, &hi_l, &lo_r, &hi_r), TWIP_OK);
  assert_float_equal(hi_l, 0.8f, 0.0);
  assert_float_equal(lo_l, -0.8f, 0.0);
  float dl, dr;
  assert_int_equal(twip_motor_drive(&mot, 0.4f, -0.8f, &dl, &dr), TWIP_OK);
  assert_float_equal(dl, 0.5f, 1e-6);
  assert_float_equal(dr, -1.0f, 1e-6);
}

static void current_and_duty_limits_clip(void **state)
{
  (void)state;
  const twip_motor_cfg_t c = cfg_at(0.005f);
  assert_int_equal(twip_motor_init(&mot, &c), TWIP_OK);
  assert_int_equal(twip_motor_battery(&mot, raw_of(12.0f), 1u), TWIP_OK);
  assert_int_equal(twip_motor_limits(&mot, 0.0f, 30.0f, 10.0f), TWIP_OK);
  float dl, dr;
  assert_int_equal(twip_motor_drive(&mot, 5.0f, 5.0f, &dl, &dr), TWIP_OK);
  float al, ar;
  assert_int_equal(twip_motor_get_achieved(&mot, &al, &ar), TWIP_OK);
  /* at rest the current limit: eta Kt i_max (friction 0 at w = 0 in the feed-forward) */
  assert_float_equal(al, c.eta * c.kt_nm_per_a * c.i_max_a, 1e-4);
  /* at 30 rad/s the duty limit */
  assert_float_equal(dr, c.duty_max, 1e-6);
  assert_true(ar < al);
  assert_true(mot.n_current_limited >= 1u && mot.n_duty_limited >= 1u);
  /* non-finite request: zero duty, NAN */
  assert_int_equal(twip_motor_drive(&mot, NAN, 0.1f, &dl, &dr), TWIP_ERR_NAN);
  assert_float_equal(dl, 0.0f, 0.0);
}

static void allocation_stays_in_the_achievable_range(void **state)
{
  (void)state;
  static twip_control_t ctl;
  twip_control_cfg_t cc = twip_control_cfg_default;
  assert_int_equal(twip_control_init(&ctl, &cc), TWIP_OK);
  /* tilted forward: the law wants a forward torque, within the fixed cap */
  const twip_state_t est = {0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.3f, 1.0f};
  twip_control_out_t o;
  assert_int_equal(twip_control_step_hold(&ctl, &est, 0.0f, 0.0f, &o), TWIP_OK);
  const float free_l = o.tau_l_nm, free_r = o.tau_r_nm;
  assert_true(free_l > 0.1f && free_r > 0.1f);
  assert_false(o.saturated);
  /* the motor drive says only half of that is achievable forward */
  const float hl = 0.5f * free_l, hr = 0.6f * free_r;
  assert_int_equal(twip_control_init(&ctl, &cc), TWIP_OK);
  assert_int_equal(twip_control_set_wheel_limits(&ctl, true, -0.8f, hl, -0.8f, hr), TWIP_OK);
  assert_int_equal(twip_control_step_hold(&ctl, &est, 0.0f, 0.0f, &o), TWIP_OK);
  assert_true(o.saturated);
  assert_true(o.tau_l_nm <= hl + 1e-6f);
  assert_true(o.tau_r_nm <= hr + 1e-6f);
  assert_float_equal(o.tau_v_nm, hl + hr, 1e-5); /* tau_v at its achievable maximum */
  /* the saturation is remembered for the anti-windup (outer prefilter hold) */
  assert_int_equal(ctl.sat_v_prev, 1);
  /* refused: lo > hi, NaN; nothing changes */
  assert_int_equal(twip_control_set_wheel_limits(&ctl, true, 0.3f, 0.2f, -0.8f, 0.3f), TWIP_ERR_RANGE);
  assert_int_equal(twip_control_set_wheel_limits(&ctl, true, NAN, 0.2f, -0.8f, 0.3f), TWIP_ERR_NAN);
  assert_float_equal(ctl.wheel_hi_nm[0], hl, 0.0);
  /* the same limits as the cap give the fixed allocation's torques exactly */
  assert_int_equal(twip_control_init(&ctl, &cc), TWIP_OK);
  assert_int_equal(twip_control_set_wheel_limits(&ctl, true, -0.8f, 0.8f, -0.8f, 0.8f), TWIP_OK);
  assert_int_equal(twip_control_step_hold(&ctl, &est, 0.0f, 0.0f, &o), TWIP_OK);
  assert_float_equal(o.tau_l_nm, free_l, 0.0);
  assert_float_equal(o.tau_r_nm, free_r, 0.0);
}

int main(void)
{
  const struct CMUnitTest tests[] = {
    cmocka_unit_test(adc_is_validated_with_fallback),
    cmocka_unit_test(bad_config_is_refused),
    cmocka_unit_test(duty_inverts_the_motor_model),
    cmocka_unit_test(partial_bemf_compensation_leaves_damping),
    cmocka_unit_test(limits_follow_the_torque_speed_line),
    cmocka_unit_test(current_and_duty_limits_clip),
    cmocka_unit_test(allocation_stays_in_the_achievable_range),
  };
  return cmocka_run_group_tests_name("motor", tests, NULL, NULL);
}
