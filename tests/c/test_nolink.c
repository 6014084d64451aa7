/* A library built with TWIP_LINK=OFF: the link API links and says it is not
 * there; no byte is taken, nothing is sent, no GCS can be seen, and the
 * vehicle still runs (and arms only through the C API). */
#include "twip_test.h"

static void link_is_unavailable(void **state)
{
  (void)state;
  tt_new_fw();
  twip_link_stats_t st;
  assert_int_equal(twip_link_get_stats(&tt_fw, &st), TWIP_OK);
  assert_int_equal(st.enabled, 0);
  static const uint8_t bytes[] = {0xFD, 0x09, 0x00, 0x00, 0x00, 0xFF, 0xBE, 0x00, 0x00, 0x00};
  assert_int_equal(twip_link_rx(&tt_fw, bytes, sizeof bytes), 0u);
  static const uint8_t key[TWIP_LINK_KEY_LEN] = {1};
  assert_int_equal(twip_link_set_key(&tt_fw, key, TWIP_LINK_KEY_LEN, 0u), TWIP_ERR_UNAVAILABLE);
  assert_int_equal(twip_link_clear_key(&tt_fw), TWIP_ERR_UNAVAILABLE);
  uint64_t id = 99u;
  assert_int_equal(twip_link_key_id(&tt_fw, &id), TWIP_ERR_UNAVAILABLE);
  assert_true(id == 0u);
  assert_string_equal(twip_status_str(TWIP_ERR_UNAVAILABLE), "not available in this build");
  (void)tt_feed(0.0f, 400u, 1u);
  uint8_t buf[64];
  assert_int_equal(twip_link_tx(&tt_fw, buf, sizeof buf), 0u); /* no telemetry, no heartbeat */
  assert_int_equal(twip_link_get_stats(&tt_fw, &st), TWIP_OK);
  assert_int_equal(st.rx_bytes, 0u);
  assert_int_equal(st.rx_overflow_bytes, sizeof bytes);
  assert_int_equal(st.tx_frames, 0u);
  assert_int_equal(st.gcs_seen, 0);
  assert_int_equal(st.failsafe, TWIP_FS_NONE);
  /* the board's own arming path works and balances */
  assert_int_equal(twip_arm(&tt_fw, true), TWIP_OK);
  assert_int_equal(twip_set_mode(&tt_fw, TWIP_MODE_BALANCE), TWIP_OK);
  const twip_outputs_t out = tt_feed(0.1f, 1u, 1u);
  assert_true(out.tau_left_nm > 0.0f);
  assert_int_equal(out.status, TWIP_OK);
}

int main(void)
{
  const struct CMUnitTest tests[] = {
    cmocka_unit_test(link_is_unavailable),
  };
  return cmocka_run_group_tests_name("nolink", tests, NULL, NULL);
}
