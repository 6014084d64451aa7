/* The MAVLink 2 command link (link.c), with frames packed by the generated
 * MAVLink C library (this test program's own channel state, not the
 * firmware's): framing and the parser (byte by byte, bad CRC, truncated
 * frames, garbage and resync), commands and their refusals, PARAM_SET, and
 * the GCS-heartbeat failsafe. */
#include "twip_test.h"

#include <mavlink/twip/mavlink.h>

#define GCS_SYS 255
#define GCS_COMP 190

static uint8_t frame[MAVLINK_MAX_PACKET_LEN];
static uint16_t frame_len;
/* what the test saw coming back */
static mavlink_command_ack_t last_ack;
static uint32_t n_acks;
static mavlink_param_value_t last_pv;
static uint32_t n_pvs;
static uint32_t n_fw_heartbeats;
static mavlink_status_t rx_status;
static mavlink_message_t rx_msg;
static float lk_theta; /* the tilt lk_ticks holds the vehicle at */

static void lk_reset(void)
{
  tt_new_fw();
  memset(&last_ack, 0, sizeof last_ack);
  memset(&last_pv, 0, sizeof last_pv);
  n_acks = n_pvs = n_fw_heartbeats = 0u;
  memset(&rx_status, 0, sizeof rx_status);
  lk_theta = 0.0f;
}

static void pack_heartbeat(void)
{
  mavlink_message_t m;
  mavlink_msg_heartbeat_pack(GCS_SYS, GCS_COMP, &m, MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0,
                             MAV_STATE_ACTIVE);
  frame_len = mavlink_msg_to_send_buffer(frame, &m);
}

static void pack_command(uint16_t cmd, float p1, float p2)
{
  mavlink_message_t m;
  mavlink_msg_command_long_pack(GCS_SYS, GCS_COMP, &m, TWIP_LINK_SYSID, TWIP_LINK_COMPID, cmd, 0,
                                p1, p2, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f);
  frame_len = mavlink_msg_to_send_buffer(frame, &m);
}

static void pack_param_set(const char *name, float value, uint8_t type)
{
  char id[16] = {0};
  const size_t n = strlen(name);
  memcpy(id, name, n < sizeof id ? n : sizeof id); /* a 16-char id has no NUL */
  mavlink_message_t m;
  mavlink_msg_param_set_pack(GCS_SYS, GCS_COMP, &m, TWIP_LINK_SYSID, TWIP_LINK_COMPID, id, value,
                             type);
  frame_len = mavlink_msg_to_send_buffer(frame, &m);
}

static void send_bytes(const uint8_t *b, uint32_t n)
{
  assert_int_equal(twip_link_rx(&tt_fw, b, n), n);
}

static void send_frame(void)
{
  send_bytes(frame, frame_len);
}

/* n control ticks (level, still), draining and decoding the TX queue after each */
static void lk_ticks(uint32_t n)
{
  uint8_t buf[TWIP_LINK_TX_BUF];
  for (uint32_t k = 0; k < n; k++) {
    (void)tt_feed(lk_theta, 1u, 1u);
    const uint32_t got = twip_link_tx(&tt_fw, buf, sizeof buf);
    for (uint32_t i = 0; i < got; i++) {
      if (mavlink_parse_char(MAVLINK_COMM_1, buf[i], &rx_msg, &rx_status) == MAVLINK_FRAMING_OK) {
        assert_int_equal(rx_msg.sysid, TWIP_LINK_SYSID);
        switch (rx_msg.msgid) {
        case MAVLINK_MSG_ID_COMMAND_ACK:
          mavlink_msg_command_ack_decode(&rx_msg, &last_ack);
          n_acks++;
          break;
        case MAVLINK_MSG_ID_PARAM_VALUE:
          mavlink_msg_param_value_decode(&rx_msg, &last_pv);
          n_pvs++;
          break;
        case MAVLINK_MSG_ID_HEARTBEAT:
          n_fw_heartbeats++;
          break;
        default:
          break;
        }
      }
    }
  }
}

static twip_link_stats_t stats(void)
{
  twip_link_stats_t st;
  assert_int_equal(twip_link_get_stats(&tt_fw, &st), TWIP_OK);
  return st;
}

static void frame_byte_by_byte_is_accepted(void **state)
{
  (void)state;
  lk_reset();
  assert_int_equal(stats().enabled, 1);
  pack_heartbeat();
  for (uint16_t i = 0; i < frame_len; i++) {
    send_bytes(&frame[i], 1u);
    lk_ticks(1u);
    if (i + 1u < frame_len) {
      assert_int_equal(stats().rx_frames, 0u); /* not before its last byte */
    }
  }
  const twip_link_stats_t st = stats();
  assert_int_equal(st.rx_frames, 1u);
  assert_int_equal(st.gcs_heartbeats, 1u);
  assert_int_equal(st.gcs_seen, 1);
  assert_int_equal(st.rx_parsed_bytes, frame_len);
  assert_true(n_fw_heartbeats >= 1u); /* and the vehicle's own heartbeat decodes */
}

static void bad_crc_is_dropped_and_counted(void **state)
{
  (void)state;
  lk_reset();
  pack_heartbeat();
  frame[frame_len - 1u] ^= 0x5Au; /* the CRC's high byte */
  send_frame();
  lk_ticks(2u);
  twip_link_stats_t st = stats();
  assert_int_equal(st.rx_frames, 0u);
  assert_int_equal(st.drop_bad_crc, 1u);
  assert_int_equal(st.gcs_heartbeats, 0u);
  assert_int_equal(st.gcs_seen, 0);
  /* a payload byte changed: the same */
  pack_heartbeat();
  frame[12] ^= 0x01u;
  send_frame();
  lk_ticks(2u);
  st = stats();
  assert_int_equal(st.drop_bad_crc, 2u);
  assert_int_equal(st.gcs_seen, 0);
  pack_heartbeat(); /* and the next good one is taken */
  send_frame();
  lk_ticks(2u);
  assert_int_equal(stats().gcs_heartbeats, 1u);
}

static void truncated_frame_then_resync(void **state)
{
  (void)state;
  lk_reset();
  lk_ticks(300u); /* attitude and position ready: the arm below can be accepted */
  pack_command(MAV_CMD_COMPONENT_ARM_DISARM, 1.0f, 0.0f);
  send_bytes(frame, 10u); /* the first 10 bytes of an ARM command only */
  static uint8_t filler[300];
  memset(filler, 0x00, sizeof filler);
  send_bytes(filler, sizeof filler);
  lk_ticks(4u);
  twip_link_stats_t st = stats();
  assert_int_equal(st.rx_frames, 0u);
  assert_true(st.drop_bad_crc + st.drop_bad_length + st.drop_unknown_msgid >= 1u);
  assert_false(twip_get_armed(&tt_fw)); /* a truncated arm never arms */
  assert_int_equal(n_acks, 0u);
  send_frame(); /* the whole command now */
  lk_ticks(3u);
  st = stats();
  assert_int_equal(st.rx_frames, 1u);
  assert_int_equal(n_acks, 1u);
  assert_int_equal(last_ack.command, MAV_CMD_COMPONENT_ARM_DISARM);
  assert_int_equal(last_ack.result, MAV_RESULT_ACCEPTED);
  assert_true(twip_get_armed(&tt_fw));
}

static void garbage_then_frames(void **state)
{
  (void)state;
  lk_reset();
  /* pseudo-random bytes (a fixed LCG, so the test is deterministic), with
   * frame starts among them, then a maximal frame's worth of filler */
  static uint8_t junk[700];
  uint32_t x = 12345u;
  for (size_t i = 0; i < sizeof junk; i++) {
    x = x * 1103515245u + 12345u;
    junk[i] = (uint8_t)(x >> 16);
  }
  junk[0] = 0xFD;
  junk[100] = 0xFE; /* a v1 start too */
  memset(&junk[sizeof junk - 300u], 0, 300u);
  send_bytes(junk, sizeof junk);
  lk_ticks(8u);
  twip_link_stats_t st = stats();
  assert_int_equal(st.rx_parsed_bytes, sizeof junk);
  assert_int_equal(st.gcs_seen, 0);
  assert_false(twip_get_armed(&tt_fw));
  pack_heartbeat();
  send_frame();
  lk_ticks(2u);
  st = stats();
  assert_int_equal(st.gcs_heartbeats, 1u); /* back in sync */
}

/* A false start byte whose fake length swallows a real frame: the parser
 * rescans the bytes after it once the false frame fails, and the real frame
 * is taken (the old parser discarded them with the false frame). Both a
 * MAVLink 2 and a MAVLink 1 false start. */
static void false_start_swallowing_a_frame_is_rescanned(void **state)
{
  (void)state;
  lk_reset();
  static const uint8_t v2_false[] = {0xFD, 40u, 0x00, 0x00}; /* 52 bytes long, it claims */
  static const uint8_t v1_false[] = {0xFE, 60u};             /* 68 bytes long */
  static uint8_t filler[80];
  memset(filler, 0x00, sizeof filler);
  pack_heartbeat();
  send_bytes(v2_false, sizeof v2_false);
  send_frame(); /* inside the false frame's length */
  send_bytes(filler, sizeof filler);
  lk_ticks(3u);
  twip_link_stats_t st = stats();
  assert_int_equal(st.gcs_heartbeats, 1u);
  assert_int_equal(st.rx_frames, 1u);
  assert_true(st.rx_rescans >= 1u);
  assert_true(st.drop_bad_crc + st.drop_unknown_msgid >= 1u);
  assert_int_equal(st.rx_parsed_bytes, sizeof v2_false + frame_len + sizeof filler);
  assert_true(st.rx_rescanned_bytes >= frame_len);
  send_bytes(v1_false, sizeof v1_false);
  send_frame();
  send_bytes(filler, sizeof filler);
  lk_ticks(3u);
  st = stats();
  assert_int_equal(st.gcs_heartbeats, 2u);
  assert_int_equal(st.rx_frames, 2u);
  assert_int_equal(st.rx_parsed_bytes, sizeof v1_false + sizeof v2_false + 2u * (frame_len + sizeof filler));
}

/* Random bytes (fixed seeds) interleaved with frames, about 40 bytes a tick
 * (8 KB/s at 200 Hz): every frame is taken, no false one. */
static void random_bytes_between_frames_lose_no_frame(void **state)
{
  (void)state;
  static const uint32_t seeds[] = {1u, 2u, 3u, 12345u};
  for (uint32_t s = 0; s < (uint32_t)(sizeof seeds / sizeof seeds[0]); s++) {
    lk_reset();
    uint32_t x = seeds[s];
    uint32_t sent = 0u;
    uint32_t junk_total = 0u;
    for (uint32_t k = 0; k < 200u; k++) {
      uint8_t junk[200];
      x = x * 1103515245u + 12345u;
      const uint32_t n = (x >> 16) % 200u; /* 0..199 random bytes before each frame */
      for (uint32_t i = 0; i < n; i++) {
        x = x * 1103515245u + 12345u;
        junk[i] = (uint8_t)(x >> 16);
      }
      send_bytes(junk, n);
      junk_total += n;
      pack_heartbeat();
      send_frame();
      sent++;
      lk_ticks(3u);
    }
    static uint8_t tail[300]; /* the last false frame, if any, ends in this */
    memset(tail, 0x00, sizeof tail);
    send_bytes(tail, sizeof tail);
    lk_ticks(10u);
    const twip_link_stats_t st = stats();
    assert_true(junk_total > 15000u);
    assert_int_equal(st.gcs_heartbeats, sent);
    assert_int_equal(st.rx_frames, sent); /* no false frame accepted */
    assert_int_equal(st.rx_handled, sent); /* and nothing acted on but the heartbeats */
    assert_int_equal(st.rx_parsed_bytes, st.rx_bytes);
    assert_true(st.rx_rescans > 0u);
    assert_false(twip_get_armed(&tt_fw));
  }
}

/* A false start byte at the end of a burst of noise: its fake length would
 * hold the real frame after it until more bytes came (seconds, at one
 * heartbeat a second). Once every byte of it is parsed and it has been under
 * way TWIP_LINK_RX_FRAME_TIMEOUT_S, it is abandoned and the rest rescanned. */
static void stale_false_start_times_out(void **state)
{
  (void)state;
  lk_reset();
  static const uint8_t v1_false[] = {0xFE, 250u}; /* 258 bytes long, it claims */
  pack_heartbeat();
  send_bytes(v1_false, sizeof v1_false);
  send_frame();
  const uint32_t tout = (uint32_t)(TWIP_LINK_RX_FRAME_TIMEOUT_S * tt_fw.cfg.rate_hz);
  lk_ticks(tout - 5u);
  twip_link_stats_t st = stats();
  assert_int_equal(st.gcs_heartbeats, 0u); /* still inside the false frame */
  assert_int_equal(st.rx_frame_timeouts, 0u);
  lk_ticks(10u);
  st = stats();
  assert_int_equal(st.gcs_heartbeats, 1u);
  assert_int_equal(st.rx_frame_timeouts, 1u);
  assert_int_equal(st.rx_parsed_bytes, sizeof v1_false + frame_len);
}

static void foreign_and_v1_frames_are_dropped(void **state)
{
  (void)state;
  lk_reset();
  lk_ticks(300u);
  mavlink_message_t m;
  mavlink_msg_command_long_pack(GCS_SYS, GCS_COMP, &m, 7, TWIP_LINK_COMPID,
                                MAV_CMD_COMPONENT_ARM_DISARM, 0, 1.0f, 0, 0, 0, 0, 0, 0);
  frame_len = mavlink_msg_to_send_buffer(frame, &m); /* for vehicle 7 */
  send_frame();
  lk_ticks(2u);
  assert_int_equal(stats().drop_not_for_us, 1u);
  assert_false(twip_get_armed(&tt_fw));
  /* the same command as a MAVLink 1 frame */
  mavlink_status_t *chan = mavlink_get_channel_status(MAVLINK_COMM_0);
  chan->flags |= MAVLINK_STATUS_FLAG_OUT_MAVLINK1;
  pack_command(MAV_CMD_COMPONENT_ARM_DISARM, 1.0f, 0.0f);
  chan->flags &= (uint8_t)~MAVLINK_STATUS_FLAG_OUT_MAVLINK1;
  assert_int_equal(frame[0], MAVLINK_STX_MAVLINK1);
  send_frame();
  lk_ticks(2u);
  assert_int_equal(stats().drop_v1, 1u);
  assert_false(twip_get_armed(&tt_fw));
  assert_int_equal(n_acks, 0u);
}

static void arm_refusal_over_the_link(void **state)
{
  (void)state;
  lk_reset();
  lk_theta = 0.6f; /* held too far tilted (beyond SAFE_ARM_TILT) */
  lk_ticks(200u);
  assert_int_equal(twip_arm_check(&tt_fw), TWIP_REASON_TILT_TOO_LARGE);
  n_acks = 0u;
  pack_command(MAV_CMD_COMPONENT_ARM_DISARM, 1.0f, 0.0f);
  send_frame();
  lk_ticks(3u);
  assert_int_equal(n_acks, 1u);
  assert_int_equal(last_ack.command, MAV_CMD_COMPONENT_ARM_DISARM);
  assert_int_equal(last_ack.result, MAV_RESULT_TEMPORARILY_REJECTED);
  assert_int_equal(last_ack.result_param2, TWIP_REASON_TILT_TOO_LARGE);
  assert_false(twip_get_armed(&tt_fw));
  assert_int_equal(stats().cmd_rejected, 1u);
  lk_theta = 0.0f; /* upright again: the same command arms */
  lk_ticks(400u);
  send_frame();
  lk_ticks(3u);
  assert_int_equal(last_ack.result, MAV_RESULT_ACCEPTED);
  assert_true(twip_get_armed(&tt_fw));
}

static void param_set_over_the_link(void **state)
{
  (void)state;
  lk_reset();
  pack_param_set("CTRL_TAU_MAX", 0.5f, MAV_PARAM_TYPE_REAL32);
  send_frame();
  lk_ticks(2u);
  assert_int_equal(n_pvs, 1u);
  assert_float_equal(last_pv.param_value, 0.5f, 0.0);
  assert_float_equal(tt_param("CTRL_TAU_MAX"), 0.5f, 0.0);
  assert_int_equal(stats().param_sets_accepted, 1u);
  pack_param_set("CTRL_TAU_MAX", 1000.0f, MAV_PARAM_TYPE_REAL32); /* out of range */
  send_frame();
  lk_ticks(2u);
  assert_int_equal(n_pvs, 2u);
  assert_float_equal(last_pv.param_value, 0.5f, 0.0); /* the echo is the value in force */
  assert_float_equal(tt_param("CTRL_TAU_MAX"), 0.5f, 0.0);
  assert_int_equal(stats().param_sets_refused, 1u);
  pack_param_set("NO_SUCH_PARAM", 1.0f, MAV_PARAM_TYPE_REAL32);
  send_frame();
  lk_ticks(2u);
  assert_int_equal(stats().param_unknown, 1u);
}

static void gcs_heartbeat_failsafe(void **state)
{
  (void)state;
  lk_reset();
  const float rate = tt_fw.cfg.rate_hz;
  const float hold = tt_param("FS_GCS_HOLD_S");
  const float stop = tt_param("FS_GCS_STOP_S");
  for (int s = 0; s < 2; s++) { /* 2 s with the GCS's 1 Hz heartbeat */
    pack_heartbeat();
    send_frame();
    lk_ticks((uint32_t)rate);
  }
  pack_command(MAV_CMD_COMPONENT_ARM_DISARM, 1.0f, 0.0f);
  send_frame();
  lk_ticks(2u);
  assert_true(twip_get_armed(&tt_fw));
  pack_command(MAV_CMD_DO_SET_MODE, (float)MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, (float)TWIP_MODE_TRACK);
  send_frame();
  lk_ticks(2u);
  assert_int_equal(last_ack.result, MAV_RESULT_ACCEPTED);
  assert_int_equal(twip_get_mode(&tt_fw), TWIP_MODE_TRACK);
  /* the GCS goes quiet: TRACK holds until FS_GCS_HOLD_S, then BALANCE */
  const float age = stats().gcs_hb_age_s; /* since the last heartbeat */
  assert_true(age > 0.0f && age < hold);
  lk_ticks((uint32_t)((hold - age) * rate) - 3u);
  assert_int_equal(twip_get_mode(&tt_fw), TWIP_MODE_TRACK);
  lk_ticks(6u);
  assert_int_equal(twip_get_mode(&tt_fw), TWIP_MODE_BALANCE);
  twip_link_stats_t st = stats();
  assert_int_equal(st.failsafe, TWIP_FS_HOLD);
  assert_int_equal(st.failsafe_holds, 1u);
  assert_true(twip_get_armed(&tt_fw));
  assert_int_equal(twip_mode_check(&tt_fw, TWIP_MODE_TRACK), TWIP_REASON_GCS_LINK_LOST);
  /* ... and the latched controlled stop at FS_GCS_STOP_S */
  lk_ticks((uint32_t)((stop - hold) * rate) + 2u);
  st = stats();
  assert_int_equal(st.failsafe, TWIP_FS_STOP);
  assert_int_equal(st.failsafe_stops, 1u);
  assert_int_equal(twip_get_mode(&tt_fw), TWIP_MODE_BALANCE);
  /* heartbeats back: nothing resumes by itself ... */
  pack_heartbeat();
  send_frame();
  lk_ticks(2u);
  assert_int_equal(stats().failsafe, TWIP_FS_STOP);
  assert_int_equal(twip_get_mode(&tt_fw), TWIP_MODE_BALANCE);
  /* ... a mode command with the heartbeat fresh clears it */
  pack_command(MAV_CMD_DO_SET_MODE, (float)MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, (float)TWIP_MODE_TRACK);
  send_frame();
  lk_ticks(2u);
  assert_int_equal(last_ack.result, MAV_RESULT_ACCEPTED);
  assert_int_equal(stats().failsafe, TWIP_FS_NONE);
  assert_int_equal(twip_get_mode(&tt_fw), TWIP_MODE_TRACK);
}

int main(void)
{
  const struct CMUnitTest tests[] = {
    cmocka_unit_test(frame_byte_by_byte_is_accepted),
    cmocka_unit_test(bad_crc_is_dropped_and_counted),
    cmocka_unit_test(truncated_frame_then_resync),
    cmocka_unit_test(garbage_then_frames),
    cmocka_unit_test(foreign_and_v1_frames_are_dropped),
    cmocka_unit_test(false_start_swallowing_a_frame_is_rescanned),
    cmocka_unit_test(random_bytes_between_frames_lose_no_frame),
    cmocka_unit_test(stale_false_start_times_out),
    cmocka_unit_test(arm_refusal_over_the_link),
    cmocka_unit_test(param_set_over_the_link),
    cmocka_unit_test(gcs_heartbeat_failsafe),
  };
  return cmocka_run_group_tests_name("link", tests, NULL, NULL);
}
