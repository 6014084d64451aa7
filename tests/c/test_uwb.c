/* The UWB solver (uwb.c): a known geometry solves to the true position;
 * degenerate, NaN and inconsistent input is refused; the freshness rule. */
#include "twip_test.h"

static twip_uwb_t uwb;

static void ranges_from(const float p[3], float r[TWIP_UWB_N_ANCHORS])
{
  for (int i = 0; i < TWIP_UWB_N_ANCHORS; i++) {
    const float dx = p[0] - twip_uwb_cfg_default.anchor_m[i][0];
    const float dy = p[1] - twip_uwb_cfg_default.anchor_m[i][1];
    const float dz = p[2] - twip_uwb_cfg_default.anchor_m[i][2];
    r[i] = sqrtf(dx * dx + dy * dy + dz * dz);
  }
}

static void known_geometry_solves_to_truth(void **state)
{
  (void)state;
  assert_int_equal(twip_uwb_init(&uwb, &twip_uwb_cfg_default), TWIP_OK);
  static const float truth[][2] = {{0.0f, 0.0f}, {1.0f, -2.0f}, {-4.5f, 3.25f}, {5.0f, 5.0f}};
  for (size_t k = 0; k < sizeof truth / sizeof truth[0]; k++) {
    const float p[3] = {truth[k][0], truth[k][1], twip_uwb_cfg_default.tag_height_m};
    float r[TWIP_UWB_N_ANCHORS];
    ranges_from(p, r);
    twip_uwb_fix_t fix;
    assert_int_equal(twip_uwb_solve(&uwb, r, 0xFu, &fix), TWIP_OK);
    assert_true(fix.valid);
    assert_true(fix.mode_2d);
    assert_int_equal(fix.n_used, 4);
    assert_float_equal(fix.pos_m[0], p[0], 2e-3);
    assert_float_equal(fix.pos_m[1], p[1], 2e-3);
    assert_float_equal(fix.pos_m[2], p[2], 1e-6); /* the known height */
    assert_true(fix.residual_m < 1e-3f);
    /* three anchors are enough in 2-D */
    assert_int_equal(twip_uwb_solve(&uwb, r, 0x7u, &fix), TWIP_OK);
    assert_float_equal(fix.pos_m[0], p[0], 2e-3);
    assert_float_equal(fix.pos_m[1], p[1], 2e-3);
  }
}

static void bad_input_is_refused(void **state)
{
  (void)state;
  assert_int_equal(twip_uwb_init(&uwb, &twip_uwb_cfg_default), TWIP_OK);
  const float p[3] = {1.0f, 2.0f, twip_uwb_cfg_default.tag_height_m};
  float r[TWIP_UWB_N_ANCHORS];
  twip_uwb_fix_t fix;
  ranges_from(p, r);
  assert_int_equal(twip_uwb_solve(&uwb, r, 0x3u, &fix), TWIP_ERR_DEGENERATE); /* two anchors */
  assert_false(fix.valid);
  assert_int_equal(twip_uwb_solve(&uwb, r, 0x1Fu, &fix), TWIP_ERR_INVALID);
  float bad[TWIP_UWB_N_ANCHORS];
  memcpy(bad, r, sizeof bad);
  bad[2] = NAN;
  assert_int_equal(twip_uwb_solve(&uwb, bad, 0xFu, &fix), TWIP_ERR_NAN);
  assert_false(fix.valid);
  bad[2] = -1.0f;
  assert_int_equal(twip_uwb_solve(&uwb, bad, 0xFu, &fix), TWIP_ERR_RANGE);
  memcpy(bad, r, sizeof bad);
  bad[1] += 2.0f; /* one range 2 m long: inconsistent, flagged by the residual */
  assert_int_equal(twip_uwb_solve(&uwb, bad, 0xFu, &fix), TWIP_ERR_INVALID);
  assert_false(fix.valid);
  assert_true(fix.residual_m > twip_uwb_cfg_default.max_residual_m);
  assert_int_equal(twip_uwb_solve(&uwb, r, 0xFu, NULL), TWIP_ERR_NULL);

  /* collinear anchors: no 2-D answer */
  twip_uwb_cfg_t line = twip_uwb_cfg_default;
  for (int i = 0; i < TWIP_UWB_N_ANCHORS; i++) {
    line.anchor_m[i][0] = 2.0f * (float)i;
    line.anchor_m[i][1] = 0.0f;
    line.anchor_m[i][2] = 2.0f;
  }
  assert_int_equal(twip_uwb_init(&uwb, &line), TWIP_OK);
  assert_int_equal(twip_uwb_solve(&uwb, r, 0xFu, &fix), TWIP_ERR_DEGENERATE);
  assert_false(fix.valid);

  twip_uwb_cfg_t nan_cfg = twip_uwb_cfg_default;
  nan_cfg.anchor_m[0][0] = NAN;
  assert_int_equal(twip_uwb_init(&uwb, &nan_cfg), TWIP_ERR_NAN);
}

static void update_freshness(void **state)
{
  (void)state;
  assert_int_equal(twip_uwb_init(&uwb, &twip_uwb_cfg_default), TWIP_OK);
  const float p[3] = {-1.0f, 0.5f, twip_uwb_cfg_default.tag_height_m};
  float r[TWIP_UWB_N_ANCHORS];
  ranges_from(p, r);
  twip_uwb_fix_t fix;
  assert_int_equal(twip_uwb_update(&uwb, r, 0x3u, 1u, &fix), 0); /* waiting: two fresh */
  assert_int_equal(twip_uwb_update(&uwb, r, 0x4u, 2u, &fix), 1); /* three fresh, A3 never seen */
  assert_true(fix.valid);
  assert_int_equal(fix.used_mask, 0x7u);
  assert_float_equal(fix.pos_m[0], p[0], 2e-3);
  assert_int_equal(twip_uwb_update(&uwb, r, 0x0u, 3u, &fix), 0); /* each range used once */
  float bad[TWIP_UWB_N_ANCHORS];
  memcpy(bad, r, sizeof bad);
  bad[0] = NAN;
  assert_int_equal(twip_uwb_update(&uwb, bad, 0x1u, 4u, &fix), 0);
  assert_int_equal(uwb.n_rejected[0], 1u);
  assert_int_equal(twip_uwb_update(&uwb, r, 0x10u, 5u, &fix), TWIP_ERR_INVALID);
  assert_int_equal(twip_uwb_update(&uwb, r, 0xFu, 6u, &fix), 1);
  assert_int_equal(fix.used_mask, 0xFu);
  assert_float_equal(fix.pos_m[1], p[1], 2e-3);
}

int main(void)
{
  const struct CMUnitTest tests[] = {
    cmocka_unit_test(known_geometry_solves_to_truth),
    cmocka_unit_test(bad_input_is_refused),
    cmocka_unit_test(update_freshness),
  };
  return cmocka_run_group_tests_name("uwb", tests, NULL, NULL);
}
