/* The parameter machinery (params.c) and the firmware's table (twip.c). */
#include "twip_test.h"

static void table_is_well_formed_and_defaults_hold(void **state)
{
  (void)state;
  assert_int_equal(twip_param_count(), TWIP_PARAM_COUNT);
  assert_null(twip_param_desc(TWIP_PARAM_COUNT));
  twip_cfg_t cfg;
  twip_cfg_defaults(&cfg); /* exactly the defaults (tt_new_fw sets IMU_BOOT_REQ = 0) */
  assert_int_equal(twip_init(&tt_fw, &cfg), TWIP_OK);
  for (uint32_t i = 0; i < twip_param_count(); i++) {
    const twip_param_desc_t *d = twip_param_desc(i);
    assert_non_null(d);
    assert_non_null(d->name);
    const size_t len = strlen(d->name);
    assert_true(len >= 1u && len <= TWIP_PARAM_NAME_MAX);
    float def = NAN;
    float now = NAN;
    assert_int_equal(twip_param_default(i, &def), TWIP_OK);
    float def_fw = NAN; /* the scratch-built default: the same, and the object unchanged */
    assert_int_equal(twip_param_default_fw(&tt_fw, i, &def_fw), TWIP_OK);
    assert_float_equal(def_fw, def, 0.0);
    assert_int_equal(twip_param_check(d, def), TWIP_OK);
    assert_true(d->min <= def && def <= d->max);
    /* a fresh object holds every default */
    assert_int_equal(twip_param_read(&tt_fw, i, &now), TWIP_OK);
    assert_float_equal(now, def, 0.0);
    /* both lookups find it by name, and only it */
    assert_int_equal(twip_param_index(d->name), (int32_t)i);
    assert_int_equal(twip_param_index_fw(&tt_fw, d->name), (int32_t)i);
    for (uint32_t j = 0; j < i; j++) {
      assert_string_not_equal(d->name, twip_param_desc(j)->name);
    }
  }
  assert_int_equal(twip_param_index("NO_SUCH_PARAM"), -1);
  assert_int_equal(twip_param_index_fw(&tt_fw, "NO_SUCH_PARAM"), -1);
  assert_int_equal(twip_param_index_fw(&tt_fw, "CTRL_TAU_MA"), -1); /* a prefix is not a match */
  float v = 0.0f;
  assert_int_equal(twip_param_default(TWIP_PARAM_COUNT, &v), TWIP_ERR_NOT_FOUND);
  assert_int_equal(twip_param_default_fw(NULL, 0u, &v), TWIP_ERR_NULL);
  assert_int_equal(twip_param_read(&tt_fw, TWIP_PARAM_COUNT, &v), TWIP_ERR_NOT_FOUND);
}

static void set_by_name_reads_back(void **state)
{
  (void)state;
  tt_new_fw();
  assert_float_equal(tt_param("CTRL_TAU_MAX"), 0.8f, 1e-6);
  assert_int_equal(tt_set("CTRL_TAU_MAX", 0.5f), TWIP_OK);
  assert_float_equal(tt_param("CTRL_TAU_MAX"), 0.5f, 0.0);
  assert_float_equal(tt_fw.cfg.ctrl.tau_wheel_max_nm, 0.5f, 0.0); /* where the controller reads it */
  assert_int_equal(tt_set("CTRL_INNER", 1.0f), TWIP_OK);
  assert_int_equal(tt_fw.cfg.ctrl.inner, 1);
  assert_int_equal(tt_set("SYS_RATE_HZ", 400.0f), TWIP_OK);
  assert_float_equal(tt_fw.cfg.rate_hz, 400.0f, 0.0);
}

/* A refused write changes nothing at all: the whole configuration is compared. */
static void refusals_change_nothing(void **state)
{
  (void)state;
  static twip_cfg_t before;
  tt_new_fw();
  before = tt_fw.cfg;
  static const struct {
    const char *name;
    float value;
    twip_status_t want;
  } bad[] = {
    {"SYS_RATE_HZ", 50.0f, TWIP_ERR_RANGE},     /* below 100 */
    {"SYS_RATE_HZ", 1000.5f, TWIP_ERR_RANGE},
    {"SAFE_TIP_RAD", -1.0f, TWIP_ERR_RANGE},
    {"CTRL_TAU_MAX", NAN, TWIP_ERR_NAN},
    {"CTRL_TAU_MAX", INFINITY, TWIP_ERR_NAN},
    {"CTRL_INNER", 1.5f, TWIP_ERR_TYPE},        /* an integer parameter */
    {"EST_INIT_FIXES", 0.0f, TWIP_ERR_RANGE},
  };
  for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
    assert_int_equal(tt_set(bad[i].name, bad[i].value), bad[i].want);
    assert_memory_equal(&tt_fw.cfg, &before, sizeof before);
  }
  assert_int_equal(twip_param_write(&tt_fw, TWIP_PARAM_COUNT, 1.0f), TWIP_ERR_NOT_FOUND);
  assert_int_equal(twip_param_write(NULL, 0u, 1.0f), TWIP_ERR_NULL);
  assert_memory_equal(&tt_fw.cfg, &before, sizeof before);
}

static void writes_while_armed(void **state)
{
  (void)state;
  tt_new_fw();
  (void)tt_feed(0.0f, 300u, 1u);
  assert_int_equal(twip_arm(&tt_fw, true), TWIP_OK);
  const float tau = tt_param("CTRL_TAU_MAX");
  assert_int_equal(tt_set("CTRL_TAU_MAX", 0.5f), TWIP_ERR_STATE); /* a gain never changes armed */
  assert_float_equal(tt_param("CTRL_TAU_MAX"), tau, 0.0);
  const int32_t i = twip_param_index("TEL_ATT_HZ");
  assert_true((twip_param_desc((uint32_t)i)->groups & TWIP_PARAM_ARMED_OK) != 0u);
  assert_int_equal(tt_set("TEL_ATT_HZ", 2.0f), TWIP_OK);          /* telemetry may */
  assert_float_equal(tt_param("TEL_ATT_HZ"), 2.0f, 0.0);
}

/* The generic machinery on a descriptor of each type. */
static void put_get_each_type(void **state)
{
  (void)state;
  static const uint8_t types[] = {TWIP_PARAM_U8, TWIP_PARAM_I8, TWIP_PARAM_U16, TWIP_PARAM_I16,
                                  TWIP_PARAM_U32, TWIP_PARAM_I32};
  for (size_t t = 0; t < sizeof types; t++) {
    const bool is_signed = types[t] == TWIP_PARAM_I8 || types[t] == TWIP_PARAM_I16 ||
                           types[t] == TWIP_PARAM_I32;
    const twip_param_desc_t d = {"TEST_P", types[t], 0u, 0u, is_signed ? -5.0f : 0.0f, 100.0f, "", ""};
    union {
      uint32_t u;
      uint8_t b[8];
    } store = {0};
    assert_int_equal(twip_param_put(&d, &store, 42.0f), TWIP_OK);
    assert_float_equal(twip_param_get(&d, &store), 42.0f, 0.0);
    assert_int_equal(twip_param_put(&d, &store, 2.5f), TWIP_ERR_TYPE);
    assert_int_equal(twip_param_put(&d, &store, 101.0f), TWIP_ERR_RANGE);
    assert_int_equal(twip_param_put(&d, &store, NAN), TWIP_ERR_NAN);
    assert_float_equal(twip_param_get(&d, &store), 42.0f, 0.0);
    if (is_signed) {
      assert_int_equal(twip_param_put(&d, &store, -5.0f), TWIP_OK);
      assert_float_equal(twip_param_get(&d, &store), -5.0f, 0.0);
    }
  }
  const twip_param_desc_t f = {"TEST_F", TWIP_PARAM_F32, 0u, 0u, -1.0f, 1.0f, "", ""};
  float x = 0.0f;
  assert_int_equal(twip_param_put(&f, &x, 1.0f), TWIP_OK);     /* bounds inclusive */
  assert_int_equal(twip_param_put(&f, &x, -1.0f), TWIP_OK);
  assert_int_equal(twip_param_put(&f, &x, 1.0001f), TWIP_ERR_RANGE);
  assert_int_equal(twip_param_put(&f, &x, -INFINITY), TWIP_ERR_NAN);
  assert_float_equal(x, -1.0f, 0.0);
}

int main(void)
{
  const struct CMUnitTest tests[] = {
    cmocka_unit_test(table_is_well_formed_and_defaults_hold),
    cmocka_unit_test(set_by_name_reads_back),
    cmocka_unit_test(refusals_change_nothing),
    cmocka_unit_test(writes_while_armed),
    cmocka_unit_test(put_get_each_type),
  };
  return cmocka_run_group_tests_name("params", tests, NULL, NULL);
}
