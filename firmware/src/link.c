/**
 * @file link.c
 * @brief The MAVLink 2 command link (see link.h and docs/link.md).
 *
 * The MAVLink C library is generated at build time by pymavlink's mavgen from
 * firmware/mavlink/twip.xml and included as a system header (it is not
 * -Wconversion clean; our own code keeps every warning). Only the
 * caller-buffer entry points are used — mavlink_frame_char_buffer() with our
 * own mavlink_status_t/mavlink_message_t, mavlink_msg_*_pack_status() with our
 * own TX status — so no MAVLink channel globals exist: the channel accessors
 * are declared here and deliberately never defined, so any use of a
 * channel-indexed helper fails to link.
 *
 * Signing (docs/security.md) is MAVLink 2's, with the generated library's
 * SHA-256 (mavlink_sha256.h), one mavlink_signing_t (key, our timestamp) and
 * one bounded mavlink_signing_streams_t per firmware object, inside the opaque
 * state block. The hashing is time-sliced: the generated parser and packer
 * never sign or check (their status structs have no signing pointer); a
 * received signed frame waits, the parser paused, while at most
 * LINK_SIG_BLOCKS SHA-256 compressions per tick check it, and a frame we send
 * is queued with its link id and timestamp set and its 6 signature bytes
 * pending, not drainable until the same per-tick budget has hashed it. One
 * SHA-256 of a frame is 2..5 compressions of ~5,000 host instructions each, so
 * a whole signature inside one tick would break the tick's cycle budget
 * (docs/target.md). sig_step() follows mavlink_sha256_final_48()'s padding and
 * sig_check_streams() mavlink_signature_check()'s replay rules, plus the
 * LINK_TS_AHEAD bound and least-recently-used eviction (docs/security.md); the
 * SHA-256 compression itself is the generated mavlink_sha256_calc().
 */
#include "twip/twip.h"
#include "common_priv.h"

#include "link_priv.h"

#include <math.h>
#include <string.h>

const twip_link_cfg_t twip_link_cfg_default = {
  .rx_budget = 256u,
  .rx_frames_max = 2u,
  .sig_blocks = 1u,
  .param_hz = 20.0f,
  .tel_att_hz = 10.0f,
  .tel_pos_hz = 5.0f,
  .tel_sys_hz = 1.0f,
  .tel_trk_hz = 5.0f,
  .fs_hold_s = 2.0f,
  .fs_stop_s = 10.0f,
  .man_v_max_mps = 0.5f,
  .man_w_max_radps = 1.5f,
  .man_timeout_s = 0.5f,
  .sign_ahead_s = 60u,
};

static bool in_range(float x, float lo, float hi)
{
  return x >= lo && x <= hi;
}

twip_status_t twip_link_cfg_check(const twip_link_cfg_t *c)
{
  if (c == NULL) {
    return TWIP_ERR_NULL;
  }
  const float f[] = {c->param_hz, c->tel_att_hz, c->tel_pos_hz, c->tel_sys_hz, c->tel_trk_hz,
                     c->fs_hold_s, c->fs_stop_s, c->man_v_max_mps, c->man_w_max_radps,
                     c->man_timeout_s};
  for (uint32_t i = 0; i < (uint32_t)(sizeof f / sizeof f[0]); i++) {
    if (!twip_finite(f[i])) {
      return TWIP_ERR_NAN;
    }
  }
  if (c->rx_budget < 16u || c->rx_budget > TWIP_LINK_RX_BUF || c->rx_frames_max < 1u ||
      c->rx_frames_max > 32u || c->sig_blocks < 1u || c->sig_blocks > 16u || !in_range(c->param_hz, 1.0f, 200.0f) ||
      !in_range(c->tel_att_hz, 0.0f, 50.0f) || !in_range(c->tel_pos_hz, 0.0f, 50.0f) ||
      !in_range(c->tel_sys_hz, 0.0f, 10.0f) || !in_range(c->tel_trk_hz, 0.0f, 50.0f) ||
      !in_range(c->fs_hold_s, 0.5f, 60.0f) || !in_range(c->fs_stop_s, 1.0f, 600.0f) ||
      !(c->fs_stop_s > c->fs_hold_s) || !in_range(c->man_v_max_mps, 0.0f, 2.0f) ||
      !in_range(c->man_w_max_radps, 0.0f, 6.0f) || !in_range(c->man_timeout_s, 0.05f, 5.0f) ||
      c->sign_ahead_s < 1u || c->sign_ahead_s > 86400u) {
    return TWIP_ERR_RANGE;
  }
  return TWIP_OK;
}

/* Telemetry streams (index into tel_acc, bit of oneshot_mask). */
enum { S_HB = 0, S_ATT = 1, S_POS = 2, S_SYS = 3, S_TRK = 4, S_VER = 5 };

twip_status_t twip_link_init(twip_link_t *ctx, const twip_link_cfg_t *cfg)
{
  if (ctx == NULL || cfg == NULL) {
    return TWIP_ERR_NULL;
  }
  const twip_status_t st = twip_link_cfg_check(cfg);
  if (st != TWIP_OK) {
    return st;
  }
  memset(ctx, 0, sizeof *ctx); /* no key: the factory, unsigned state */
  /* the heartbeat goes out on the first tick; the other streams are staggered
   * so their frames do not all fall on the same tick */
  for (uint32_t k = 0; k < TWIP_LINK_N_STREAMS; k++) {
    ctx->tel_acc[k] = 1.0f - 0.17f * (float)k;
  }
#if defined(TWIP_HAVE_MAVLINK)
  ctx->stats.enabled = 1u;
#endif
  return TWIP_OK;
}

uint32_t twip_link_rx(twip_fw_t *fw, const uint8_t *bytes, uint32_t n)
{
  if (fw == NULL || (bytes == NULL && n > 0u)) {
    return 0u;
  }
  twip_link_t *l = &fw->link;
#if !defined(TWIP_HAVE_MAVLINK)
  l->stats.rx_overflow_bytes += n; /* no link in this build: nothing is taken */
  return 0u;
#else
  const uint32_t room = TWIP_LINK_RX_BUF - l->rx_count;
  const uint32_t take = (n < room) ? n : room;
  uint32_t tail = (l->rx_head + l->rx_count) % TWIP_LINK_RX_BUF;
  for (uint32_t i = 0; i < take; i++) {
    l->rx_buf[tail] = bytes[i];
    tail = (tail + 1u) % TWIP_LINK_RX_BUF;
  }
  l->rx_count += take;
  l->stats.rx_bytes += take;
  l->stats.rx_overflow_bytes += n - take;
  return take;
#endif
}

uint32_t twip_link_tx(twip_fw_t *fw, uint8_t *buf, uint32_t cap)
{
  if (fw == NULL || buf == NULL) {
    return 0u;
  }
  twip_link_t *l = &fw->link;
  /* not the last tx_hold bytes: frames still waiting for their signature
   * while keyed (their bytes before the hash must not go out early either) */
  const uint32_t ready = l->tx_count - l->tx_hold;
  const uint32_t n = (cap < ready) ? cap : ready;
  for (uint32_t i = 0; i < n; i++) {
    buf[i] = l->tx_buf[l->tx_head];
    l->tx_head = (l->tx_head + 1u) % TWIP_LINK_TX_BUF;
  }
  l->tx_count -= n;
  l->stats.tx_bytes += n;
  return n;
}

static bool twip_link_keyed(const twip_link_t *l);
static void sig_pending(const twip_link_t *l, twip_link_stats_t *out);

twip_status_t twip_link_get_stats(const twip_fw_t *fw, twip_link_stats_t *out)
{
  if (fw == NULL || out == NULL) {
    return TWIP_ERR_NULL;
  }
  const twip_link_t *l = &fw->link;
  *out = l->stats;
  out->tx_pending_bytes = l->tx_count;
  out->failsafe = twip_supervisor_gcs_stage(&fw->sup); /* the supervisor owns the failsafe */
  out->failsafe_holds = fw->sup.n_fs_holds;
  out->failsafe_stops = fw->sup.n_fs_stops;
  out->gcs_seen = l->gcs_seen ? 1u : 0u;
  if (l->gcs_seen && fw->cfg.rate_hz > 0.0f) {
    const int32_t d = tick_diff(fw->tick, l->gcs_hb_tick); /* wrap-safe (tick.h) */
    const uint32_t age = (d > 0) ? (uint32_t)d : 0u;
    out->gcs_hb_age_s = (float)age / fw->cfg.rate_hz;
  } else {
    out->gcs_hb_age_s = -1.0f;
  }
  out->keyed = twip_link_keyed(l) ? 1u : 0u;
  sig_pending(l, out);
  return TWIP_OK;
}

#if !defined(TWIP_HAVE_MAVLINK)
/* ---- built without the link (TWIP_LINK=OFF): twip_step() does not call the
 * link, twip_link_rx() takes no byte, nothing is queued to send, and the
 * signing calls answer TWIP_ERR_UNAVAILABLE. No GCS can ever be seen, so the
 * heartbeat failsafe never runs and the vehicle is armed only through the C
 * API (twip_arm) by the board's own code. */
static bool twip_link_keyed(const twip_link_t *l)
{
  (void)l;
  return false;
}

static void sig_pending(const twip_link_t *l, twip_link_stats_t *out)
{
  (void)l;
  out->sig_rx_pending = 0u;
  out->sig_tx_pending = 0u;
}

twip_status_t twip_link_set_key(twip_fw_t *fw, const uint8_t *key, uint32_t key_len,
                                uint64_t timestamp_10us)
{
  (void)key_len;
  (void)timestamp_10us;
  return (fw == NULL || key == NULL) ? TWIP_ERR_NULL : TWIP_ERR_UNAVAILABLE; /* no link to sign */
}

twip_status_t twip_link_clear_key(twip_fw_t *fw)
{
  return (fw == NULL) ? TWIP_ERR_NULL : TWIP_ERR_UNAVAILABLE;
}

twip_status_t twip_link_key_id(const twip_fw_t *fw, uint64_t *id_out)
{
  if (fw == NULL || id_out == NULL) {
    return TWIP_ERR_NULL;
  }
  *id_out = 0u;
  return TWIP_ERR_UNAVAILABLE;
}

uint64_t twip_link_sign_timestamp(const twip_fw_t *fw)
{
  (void)fw;
  return 0u;
}

#else /* TWIP_HAVE_MAVLINK */

/* ---- the generated MAVLink library, without any channel globals -------------- */
#define MAVLINK_HELPER static inline
#define MAVLINK_MAX_SIGNING_STREAMS TWIP_LINK_SIGN_STREAMS
#define MAVLINK_GET_CHANNEL_STATUS
#define MAVLINK_GET_CHANNEL_BUFFER
#include <mavlink/mavlink_types.h>
/* Declared, never defined: the channel-indexed helpers (static per-channel
 * state) must not be used; a use fails at link time. */
mavlink_status_t *mavlink_get_channel_status(uint8_t chan);
mavlink_message_t *mavlink_get_channel_buffer(uint8_t chan);
#include <mavlink/twip/mavlink.h>

/* One time-sliced SHA-256: the key, then `total - 32` bytes of a frame (the
 * header from the magic byte, the payload, the CRC, and the signature's link
 * id and timestamp: MAVLink 2's signature input). */
typedef struct {
  mavlink_sha256_ctx sha;
  uint16_t total;   /* bytes to hash */
  uint16_t fed;     /* bytes fed so far */
  uint8_t stage;    /* SIG_IDLE, SIG_FEED, SIG_LENGTH */
  uint8_t out[6];   /* the 48-bit signature, once done */
} sig_job_t;

enum { SIG_IDLE = 0, SIG_FEED = 1, SIG_LENGTH = 2 };

/* The MAVLink state kept in twip_link_t.mav (opaque in the public header). */
typedef struct {
  mavlink_status_t rx_status;
  mavlink_message_t rx_work;   /* the parser's frame under construction */
  mavlink_message_t rx_msg;    /* the last complete frame */
  mavlink_status_t tx_status;  /* TX sequence number */
  mavlink_message_t tx_msg;
  uint8_t tx_frame[MAVLINK_MAX_PACKET_LEN];
  mavlink_signing_t signing;   /* key, our timestamp, link id 0; never given to the generated code:
                                * rx_status/tx_status.signing stay NULL (zeroed by twip_link_init),
                                * so the parser never checks and the packer never signs */
  mavlink_signing_streams_t streams; /* replay protection, TWIP_LINK_SIGN_STREAMS entries, kept in
                                      * order of use: stream[0] the least recently used */
  uint64_t evict_floor;        /* newest last timestamp of any stream evicted so far: a new stream
                                * must be newer (else it could be an evicted stream's replay) */
  uint32_t sign_tick;          /* tick up to which the timestamp was advanced */
  sig_job_t rx_job;            /* the check of rx_msg while rx_pending */
  sig_job_t tx_job;            /* the signature of the oldest frame awaiting one */
  uint16_t sign_len[TWIP_LINK_SIGN_QUEUE];  /* whole lengths of the frames awaiting a signature */
  uint32_t sign_queued[TWIP_LINK_SIGN_QUEUE]; /* tick each was queued on */
  uint32_t rx_pending_tick;    /* tick rx_msg was parsed on */
  uint8_t sign_head;           /* oldest entry of sign_len */
  uint8_t sign_n;              /* entries in sign_len */
  uint8_t rx_pending;          /* 1: rx_msg is a signed frame awaiting its check (parser paused) */
  uint8_t turn_tx;             /* round robin between the RX check and TX signing */
  uint8_t keyed;               /* 1: a key is installed, signing required */
  uint8_t ts_synced;           /* 1: a signed frame was accepted since the last key install
                                * (wired or SETUP_SIGNING): the LINK_TS_AHEAD bound holds */
  uint8_t ahead_told;          /* 1: the "too far ahead" STATUSTEXT was sent since the last accepted frame */
} mav_state_t;

_Static_assert(sizeof(mav_state_t) <= TWIP_LINK_MAV_STATE_SIZE,
               "TWIP_LINK_MAV_STATE_SIZE too small for the MAVLink state");
_Static_assert(_Alignof(mav_state_t) <= _Alignof(uint64_t),
               "MAVLink state needs more alignment than twip_link_t.mav has");
_Static_assert((int)TWIP_MODE_MANUAL == (int)TWIP_CUSTOM_MODE_MANUAL && (int)TWIP_MODE_TRACK == (int)TWIP_CUSTOM_MODE_TRACK &&
               (int)TWIP_MODE_BALANCE == (int)TWIP_CUSTOM_MODE_BALANCE && (int)TWIP_MODE_IDLE == (int)TWIP_CUSTOM_MODE_IDLE,
               "mode numbers differ from the dialect's TWIP_CUSTOM_MODE");
_Static_assert((int)TWIP_REASON_ATTITUDE_NOT_READY == (int)TWIP_CMD_REASON_ATTITUDE_NOT_READY &&
               (int)TWIP_REASON_TILT_TOO_LARGE == (int)TWIP_CMD_REASON_TILT_TOO_LARGE &&
               (int)TWIP_REASON_IMU_FAILING == (int)TWIP_CMD_REASON_IMU_FAILING &&
               (int)TWIP_REASON_NOT_ARMED == (int)TWIP_CMD_REASON_NOT_ARMED &&
               (int)TWIP_REASON_GCS_LINK_LOST == (int)TWIP_CMD_REASON_GCS_LINK_LOST &&
               (int)TWIP_REASON_BAD_PARAM == (int)TWIP_CMD_REASON_BAD_PARAM &&
               (int)TWIP_REASON_INTERNAL == (int)TWIP_CMD_REASON_INTERNAL &&
               (int)TWIP_REASON_NO_POSITION == (int)TWIP_CMD_REASON_NO_POSITION &&
               (int)TWIP_REASON_IMU_NOT_BOOTED == (int)TWIP_CMD_REASON_IMU_NOT_BOOTED &&
               (int)TWIP_REASON_IMU_BOOT_FAILED == (int)TWIP_CMD_REASON_IMU_BOOT_FAILED &&
               (int)TWIP_REASON_NOT_CALIBRATED == (int)TWIP_CMD_REASON_NOT_CALIBRATED &&
               (int)TWIP_REASON_CAL_FAILED == (int)TWIP_CMD_REASON_CAL_FAILED &&
               (int)TWIP_REASON_BATTERY_LOW == (int)TWIP_CMD_REASON_BATTERY_LOW &&
               (int)TWIP_REASON_BATTERY_CRITICAL == (int)TWIP_CMD_REASON_BATTERY_CRITICAL &&
               (int)TWIP_REASON_MOTOR_OVERCURRENT == (int)TWIP_CMD_REASON_MOTOR_OVERCURRENT &&
               (int)TWIP_REASON_UWB_NOT_CALIBRATED == (int)TWIP_CMD_REASON_UWB_NOT_CALIBRATED &&
               (int)TWIP_REASON_TICK_FAULT == (int)TWIP_CMD_REASON_TICK_FAULT,
               "refusal reasons differ from the dialect's TWIP_CMD_REASON");
_Static_assert((int)TWIP_FS_STOP == (int)TWIP_FAILSAFE_STOP && (int)TWIP_FS_HOLD == (int)TWIP_FAILSAFE_HOLD,
               "failsafe stages differ from the dialect's TWIP_FAILSAFE");
_Static_assert(TWIP_LINK_MSG_ID_TRACKING == MAVLINK_MSG_ID_TWIP_TRACKING, "tracking message id");
_Static_assert(TWIP_PARAM_NAME_MAX == 16, "MAVLink param_id is 16 chars");

#define SYSID ((uint8_t)TWIP_LINK_SYSID)
#define COMPID ((uint8_t)TWIP_LINK_COMPID)
/* most PARAM_VALUEs one tick may queue while streaming */
#define PARAM_STREAM_MAX_PER_TICK 4u

static mav_state_t *mav(twip_link_t *l)
{
  return (mav_state_t *)(void *)l->mav.bytes;
}

static const mav_state_t *cmav(const twip_link_t *l)
{
  return (const mav_state_t *)(const void *)l->mav.bytes;
}

static bool twip_link_keyed(const twip_link_t *l)
{
  return cmav(l)->keyed != 0u;
}

static void sig_pending(const twip_link_t *l, twip_link_stats_t *out)
{
  out->sig_rx_pending = cmav(l)->rx_pending;
  out->sig_tx_pending = cmav(l)->sign_n;
}

/* The largest timestamp a 6-byte signature field carries. */
#define TS_MAX ((uint64_t)0xFFFFFFFFFFFFull)

static bool key_nonzero(const uint8_t *key)
{
  uint8_t acc = 0u;
  for (uint32_t i = 0; i < TWIP_LINK_KEY_LEN; i++) {
    acc = (uint8_t)(acc | key[i]);
  }
  return acc != 0u;
}

/* Install key (32 bytes) and move our timestamp forward to ts if it is later.
 * A key install (the wired path at boot, or an accepted SETUP_SIGNING) is a
 * first contact: our timestamp is then only a lower bound (the persisted
 * value, or the GCS's initial_timestamp), so the first signed frame accepted
 * after it may move it any distance ahead; the LINK_TS_AHEAD bound holds from
 * that frame on (docs/security.md, "Timestamp policy"). */
static void install_key(mav_state_t *m, const uint8_t *key, uint64_t ts)
{
  memcpy(m->signing.secret_key, key, TWIP_LINK_KEY_LEN);
  if (ts > m->signing.timestamp) {
    m->signing.timestamp = ts;
  }
  m->keyed = 1u;
  m->ts_synced = 0u;
  /* a hash under way started with the old key: start it again with this one
   * (frames awaiting their signature are signed with the key current when
   * their hash starts; a received frame is checked against it) */
  m->rx_job.stage = SIG_IDLE;
  m->tx_job.stage = SIG_IDLE;
}

twip_status_t twip_link_set_key(twip_fw_t *fw, const uint8_t *key, uint32_t key_len,
                                uint64_t timestamp_10us)
{
  if (fw == NULL || key == NULL) {
    return TWIP_ERR_NULL;
  }
  if (key_len != TWIP_LINK_KEY_LEN || !key_nonzero(key)) {
    return TWIP_ERR_INVALID;
  }
  if (timestamp_10us > TS_MAX) {
    return TWIP_ERR_RANGE;
  }
  if (twip_get_armed(fw)) {
    return TWIP_ERR_STATE;
  }
  install_key(mav(&fw->link), key, timestamp_10us);
  fw->link.stats.key_changes++;
  return TWIP_OK;
}

twip_status_t twip_link_clear_key(twip_fw_t *fw)
{
  if (fw == NULL) {
    return TWIP_ERR_NULL;
  }
  if (twip_get_armed(fw)) {
    return TWIP_ERR_STATE;
  }
  twip_link_t *l = &fw->link;
  mav_state_t *m = mav(l);
  memset(m->signing.secret_key, 0, sizeof m->signing.secret_key);
  memset(&m->streams, 0, sizeof m->streams);
  m->evict_floor = 0u;
  m->keyed = 0u;
  m->ts_synced = 0u;
  /* frames awaiting a signature cannot be sent any more: drop them from the
   * end of the TX queue (what is before them is signed and complete) */
  l->tx_count -= l->tx_hold;
  l->tx_hold = 0u;
  l->stats.tx_unsigned_discarded += m->sign_n;
  m->sign_n = 0u;
  m->sign_head = 0u;
  m->tx_job.stage = SIG_IDLE;
  if (m->rx_pending != 0u) { /* a signed frame and no key to check it with */
    m->rx_pending = 0u;
    m->rx_job.stage = SIG_IDLE;
    l->stats.drop_signed++;
  }
  return TWIP_OK;
}

twip_status_t twip_link_key_id(const twip_fw_t *fw, uint64_t *id_out)
{
  if (fw == NULL || id_out == NULL) {
    return TWIP_ERR_NULL;
  }
  const mav_state_t *m = cmav(&fw->link);
  *id_out = 0u;
  if (m->keyed == 0u) {
    return TWIP_OK;
  }
  mavlink_sha256_ctx ctx;
  uint8_t h[6];
  mavlink_sha256_init(&ctx);
  mavlink_sha256_update(&ctx, m->signing.secret_key, TWIP_LINK_KEY_LEN);
  mavlink_sha256_final_48(&ctx, h);
  uint64_t id = 0u;
  for (uint32_t i = 0; i < 6u; i++) {
    id = (id << 8) | h[i];
  }
  *id_out = id;
  return TWIP_OK;
}

uint64_t twip_link_sign_timestamp(const twip_fw_t *fw)
{
  return (fw == NULL) ? 0u : cmav(&fw->link)->signing.timestamp;
}

/* ---- TX ------------------------------------------------------------------------ */
static uint32_t tx_room(const twip_link_t *l)
{
  return TWIP_LINK_TX_BUF - l->tx_count;
}

/* Whether a frame of payload_len bytes can be queued now: room for it in the
 * TX ring (13 signature bytes more while keyed) and, keyed, a free slot in
 * the signing queue. Returns its whole length, or 0 when it does not fit. */
static uint32_t tx_fits(const twip_link_t *l, uint32_t payload_len)
{
  const mav_state_t *m = cmav(l);
  const bool keyed = m->keyed != 0u;
  const uint32_t need = payload_len + MAVLINK_NUM_NON_PAYLOAD_BYTES +
                        (keyed ? (uint32_t)MAVLINK_SIGNATURE_BLOCK_LEN : 0u);
  return (need > tx_room(l) || (keyed && m->sign_n >= TWIP_LINK_SIGN_QUEUE)) ? 0u : need;
}

/* Make the (unsigned) packed tx_msg a signed frame awaiting its hash: the
 * SIGNED flag, the CRC again over the changed header (what the generated
 * mavlink_finalize_message_buffer() computes for a signed frame), then link id
 * and timestamp as mavlink_sign_packet() sets them; the 6 hash bytes are
 * filled in by sig_run() before the frame can be drained. */
static void make_signed(mav_state_t *m)
{
  mavlink_message_t *msg = &m->tx_msg;
  msg->incompat_flags = (uint8_t)(msg->incompat_flags | MAVLINK_IFLAG_SIGNED);
  const uint8_t hdr[MAVLINK_CORE_HEADER_LEN] = {msg->len, msg->incompat_flags, msg->compat_flags, msg->seq,
                                                msg->sysid, msg->compid, (uint8_t)(msg->msgid & 0xFFu),
                                                (uint8_t)((msg->msgid >> 8) & 0xFFu),
                                                (uint8_t)((msg->msgid >> 16) & 0xFFu)};
  const mavlink_msg_entry_t *e = mavlink_get_msg_entry(msg->msgid);
  uint16_t ck = crc_calculate(hdr, MAVLINK_CORE_HEADER_LEN);
  crc_accumulate_buffer(&ck, _MAV_PAYLOAD(msg), msg->len);
  crc_accumulate((e != NULL) ? e->crc_extra : 0u, &ck);
  mavlink_ck_a(msg) = (uint8_t)(ck & 0xFFu);
  mavlink_ck_b(msg) = (uint8_t)(ck >> 8);
  msg->checksum = ck;
  msg->signature[0] = m->signing.link_id;
  const uint64_t ts = m->signing.timestamp;
  for (uint32_t i = 0; i < 6u; i++) {
    msg->signature[1u + i] = (uint8_t)((ts >> (8u * i)) & 0xFFu);
  }
  memset(&msg->signature[7], 0, 6);
  if (m->signing.timestamp < TS_MAX) {
    m->signing.timestamp++;
  }
}

/* Serialise the packed tx_msg and queue the whole frame, or count it dropped.
 * While keyed it is queued signed, awaiting its hash (tx_hold). */
static bool queue_msg(twip_fw_t *fw)
{
  twip_link_t *l = &fw->link;
  mav_state_t *m = mav(l);
  const bool keyed = m->keyed != 0u;
  if (tx_fits(l, m->tx_msg.len) == 0u) {
    l->stats.tx_overflow_frames++;
    return false;
  }
  if (keyed) {
    make_signed(m);
  }
  const uint32_t len = mavlink_msg_to_send_buffer(m->tx_frame, &m->tx_msg); /* = tx_fits() */
  if (keyed) {
    const uint32_t slot = ((uint32_t)m->sign_head + m->sign_n) % TWIP_LINK_SIGN_QUEUE;
    m->sign_len[slot] = (uint16_t)len;
    m->sign_queued[slot] = fw->tick;
    m->sign_n++;
    l->tx_hold += len;
  }
  const uint32_t tail = (l->tx_head + l->tx_count) % TWIP_LINK_TX_BUF;
  const uint32_t first = (len < TWIP_LINK_TX_BUF - tail) ? len : TWIP_LINK_TX_BUF - tail;
  memcpy(&l->tx_buf[tail], m->tx_frame, first); /* up to the ring's end, then from its start */
  memcpy(l->tx_buf, &m->tx_frame[first], len - first);
  l->tx_count += len;
  l->stats.tx_frames++;
  return true;
}

static uint32_t time_boot_ms(const twip_fw_t *fw, uint32_t now)
{
  /* rate_hz is 100..1000 (SYS_RATE_HZ), so the product fits a uint32_t: a
   * float -> uint64_t conversion would call libgcc's __aeabi_f2ulz, which is
   * done in double precision on a Cortex-M4F (tools/target/check.py) */
  const uint32_t r = (uint32_t)(fw->cfg.rate_hz * 1000.0f); /* mHz, <= 1e6 */
  if (r == 0u) {
    return 0u;
  }
  /* the integer part of now * 1e6 / r, mod 2^32, in 32-bit steps (the 64-bit value exactly;
   * a 64-bit division is libgcc's __aeabi_uldivmod on the Cortex-M4F, 700 B
   * of flash and a slow loop): now = a*r + b, b*1000 = d*r + e, so
   * now*1e6/r = a*1e6 + d*1000 + e*1000/r with b*1000, e*1000 < 1e9 */
  const uint32_t a = now / r, b = now % r;
  const uint32_t d = (b * 1000u) / r, e = (b * 1000u) % r;
  return a * 1000000u + d * 1000u + (e * 1000u) / r;
}

/* Copy at most n chars of src into a zero-padded n-byte field (MAVLink char
 * arrays are copied whole, so the source must be n bytes long). */
static void pad_copy(char *dst, uint32_t n, const char *src)
{
  memset(dst, 0, n);
  for (uint32_t i = 0; i < n && src != NULL && src[i] != '\0'; i++) {
    dst[i] = src[i];
  }
}

/* Append src to the NUL-terminated text in buf of size n. */
static void append(char *buf, uint32_t n, const char *src)
{
  uint32_t i = 0;
  while (i + 1u < n && buf[i] != '\0') {
    i++;
  }
  for (uint32_t j = 0; i + 1u < n && src[j] != '\0'; j++) {
    buf[i++] = src[j];
  }
  buf[i] = '\0';
}

static void send_text(twip_fw_t *fw, uint8_t severity, const char *a, const char *b, const char *c)
{
  mav_state_t *m = mav(&fw->link);
  char text[MAVLINK_MSG_STATUSTEXT_FIELD_TEXT_LEN + 1];
  text[0] = '\0';
  append(text, (uint32_t)sizeof text, a);
  append(text, (uint32_t)sizeof text, b);
  append(text, (uint32_t)sizeof text, c);
  char field[MAVLINK_MSG_STATUSTEXT_FIELD_TEXT_LEN];
  pad_copy(field, (uint32_t)sizeof field, text);
  mavlink_msg_statustext_pack_status(SYSID, COMPID, &m->tx_status, &m->tx_msg, severity, field, 0u, 0u);
  (void)queue_msg(fw);
}

static bool send_param_value(twip_fw_t *fw, uint32_t index)
{
  const twip_param_desc_t *d = twip_param_desc(index);
  float v = 0.0f;
  if (d == NULL || twip_param_read(fw, index, &v) != TWIP_OK) {
    return false;
  }
  mav_state_t *m = mav(&fw->link);
  char id[MAVLINK_MSG_PARAM_VALUE_FIELD_PARAM_ID_LEN];
  pad_copy(id, (uint32_t)sizeof id, d->name);
  mavlink_msg_param_value_pack_status(SYSID, COMPID, &m->tx_status, &m->tx_msg, id, v, d->type,
                                      (uint16_t)twip_param_count(), (uint16_t)index);
  const bool ok = queue_msg(fw);
  if (ok) {
    fw->link.stats.param_values_sent++;
  }
  return ok;
}

static void send_ack(twip_fw_t *fw, uint16_t command, uint8_t result, uint8_t reason,
                     uint8_t to_sys, uint8_t to_comp)
{
  twip_link_stats_t *s = &fw->link.stats;
  switch (result) {
  case MAV_RESULT_ACCEPTED: s->cmd_accepted++; break;
  case MAV_RESULT_DENIED: s->cmd_denied++; break;
  case MAV_RESULT_TEMPORARILY_REJECTED: s->cmd_rejected++; break;
  default: s->cmd_unsupported++; break;
  }
  mav_state_t *m = mav(&fw->link);
  mavlink_msg_command_ack_pack_status(SYSID, COMPID, &m->tx_status, &m->tx_msg, command, result, 0u,
                                      (int32_t)reason, to_sys, to_comp);
  (void)queue_msg(fw);
}

static uint8_t system_status(const twip_fw_t *fw)
{
  if (twip_supervisor_critical(&fw->sup)) { /* a failsafe or a latch */
    return MAV_STATE_CRITICAL;
  }
  return twip_get_armed(fw) ? (uint8_t)MAV_STATE_ACTIVE : (uint8_t)MAV_STATE_STANDBY;
}

static void send_heartbeat(twip_fw_t *fw)
{
  uint8_t base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
  if (twip_get_armed(fw)) {
    base |= MAV_MODE_FLAG_SAFETY_ARMED;
    if (twip_get_mode(fw) != TWIP_MODE_IDLE) {
      base |= MAV_MODE_FLAG_STABILIZE_ENABLED;
    }
    if (twip_get_mode(fw) == TWIP_MODE_TRACK) {
      base |= MAV_MODE_FLAG_AUTO_ENABLED;
    } else if (twip_get_mode(fw) == TWIP_MODE_MANUAL) {
      base |= MAV_MODE_FLAG_MANUAL_INPUT_ENABLED;
    }
  }
  mav_state_t *m = mav(&fw->link);
  mavlink_msg_heartbeat_pack_status(SYSID, COMPID, &m->tx_status, &m->tx_msg, MAV_TYPE_GROUND_ROVER,
                                    MAV_AUTOPILOT_GENERIC, base, (uint32_t)twip_get_mode(fw), system_status(fw));
  (void)queue_msg(fw);
}

/* ATTITUDE: roll 0 (not estimated), pitch = theta (> 0 leaning forward), and
 * the heading in the NED convention of LOCAL_POSITION_NED: yaw = -delta. */
static void send_attitude(twip_fw_t *fw, uint32_t now)
{
  const twip_state_t *s = &fw->state;
  mav_state_t *m = mav(&fw->link);
  mavlink_msg_attitude_pack_status(SYSID, COMPID, &m->tx_status, &m->tx_msg, time_boot_ms(fw, now),
                                   0.0f, s->theta_rad, -s->delta_rad, 0.0f, s->theta_rate_radps,
                                   -s->w_radps);
  (void)queue_msg(fw);
}

/* LOCAL_POSITION_NED: x_ned = X, y_ned = -Y, z_ned = 0 (our frame is Z-up). */
static void send_position(twip_fw_t *fw, uint32_t now)
{
  const twip_state_t *s = &fw->state;
  const float vx = s->v_mps * cosf(s->delta_rad);
  const float vy = s->v_mps * sinf(s->delta_rad);
  mav_state_t *m = mav(&fw->link);
  mavlink_msg_local_position_ned_pack_status(SYSID, COMPID, &m->tx_status, &m->tx_msg,
                                             time_boot_ms(fw, now), s->x_m, -s->y_m, 0.0f, vx, -vy,
                                             0.0f);
  (void)queue_msg(fw);
}

static uint16_t sat16(uint32_t x)
{
  return (x > 0xFFFFu) ? (uint16_t)0xFFFFu : (uint16_t)x;
}

static uint32_t rx_drops(const twip_link_stats_t *s)
{
  return s->drop_bad_crc + s->drop_unknown_msgid + s->drop_v1 + s->drop_incompat + s->drop_signed +
         s->drop_bad_length + s->rx_overflow_bytes + s->sig_bad + s->sig_replay + s->sig_old +
         s->sig_ahead + s->unsigned_dropped;
}

/* The integer part of 10000 * x / y for x <= y, y > 0 (0 for y = 0), in 32-bit steps:
 * exact while y <= 429,496 (x * 10000 fits); beyond that both are scaled
 * down first, exact to within 1 (SYS_STATUS drop_rate_comm, 0.01 % units).
 * No 64-bit division (see time_boot_ms). */
static uint16_t ratio_1e4(uint32_t x, uint32_t y)
{
  while (y > 429496u) {
    x >>= 1;
    y >>= 1;
  }
  return (y == 0u) ? (uint16_t)0u : (uint16_t)((x * 10000u) / y);
}

static void send_sys_status(twip_fw_t *fw)
{
  const uint32_t present = MAV_SYS_STATUS_SENSOR_3D_GYRO | MAV_SYS_STATUS_SENSOR_3D_ACCEL |
                           MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION |
                           MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS;
  uint32_t enabled = MAV_SYS_STATUS_SENSOR_3D_GYRO | MAV_SYS_STATUS_SENSOR_3D_ACCEL;
  if (twip_get_armed(fw) && twip_get_mode(fw) != TWIP_MODE_IDLE) {
    enabled |= MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS;
  }
  if (twip_get_armed(fw) && twip_get_mode(fw) == TWIP_MODE_TRACK) {
    enabled |= MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL;
  }
  uint32_t health = present;
  if (twip_supervisor_imu_fail_run(&fw->sup) > 0u || twip_supervisor_imu_failsafe(&fw->sup)) {
    health &= ~(uint32_t)(MAV_SYS_STATUS_SENSOR_3D_GYRO | MAV_SYS_STATUS_SENSOR_3D_ACCEL);
  }
  if (twip_supervisor_tip_latched(&fw->sup)) {
    health &= ~(uint32_t)MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION;
  }
  if (!fw->est.pos_valid) {
    health &= ~(uint32_t)MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL;
  }
  const twip_link_stats_t *s = &fw->link.stats;
  const uint32_t drops = s->drop_bad_crc + s->drop_unknown_msgid + s->drop_v1 + s->drop_incompat +
                         s->drop_signed + s->drop_bad_length;
  const uint32_t seen = drops + s->rx_frames;
  const uint16_t drop_rate = ratio_1e4(drops, seen);
  mav_state_t *m = mav(&fw->link);
  /* the supervisor's filtered battery voltage in mV (UINT16_MAX: unknown) */
  const float vb = twip_supervisor_vbatt_v(&fw->sup);
  const uint16_t vb_mv = (twip_finite(vb) && vb >= 0.0f && vb < 65.0f)
                             ? (uint16_t)(vb * 1000.0f + 0.5f)
                             : (uint16_t)UINT16_MAX;
  mavlink_msg_sys_status_pack_status(SYSID, COMPID, &m->tx_status, &m->tx_msg, present, enabled, health,
                                     0u, vb_mv, -1, -1, drop_rate, sat16(rx_drops(s)),
                                     sat16(fw->n_imu_failures), sat16(fw->n_input_errors),
                                     sat16(s->tx_overflow_frames), sat16(s->rx_overflow_bytes), 0u, 0u, 0u);
  (void)queue_msg(fw);
}

static void send_tracking(twip_fw_t *fw, uint32_t now)
{
  const twip_control_out_t *c = &fw->ctrl_out;
  const bool track = twip_get_armed(fw) && twip_get_mode(fw) == TWIP_MODE_TRACK;
  mav_state_t *m = mav(&fw->link);
  mavlink_msg_twip_tracking_pack_status(
      SYSID, COMPID, &m->tx_status, &m->tx_msg, time_boot_ms(fw, now), track ? fw->traj_t_s : 0.0f,
      c->e_x_m, c->e_y_m, c->e_delta_rad, c->s1_radps, c->s2_radps, c->tau_l_nm, c->tau_r_nm,
      c->v_d_mps, c->w_d_radps, fw->last_flags, twip_get_mode(fw), (uint8_t)fw->cfg.ctrl.inner,
      (uint8_t)fw->cfg.ctrl.outer, (uint8_t)fw->cfg.traj.type,
      twip_supervisor_gcs_stage(&fw->sup));
  (void)queue_msg(fw);
}

static void send_version(twip_fw_t *fw)
{
  const uint64_t caps = MAV_PROTOCOL_CAPABILITY_MAVLINK2 | MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST;
  const uint8_t zero8[8] = {0};
  const uint8_t zero18[18] = {0};
  mav_state_t *m = mav(&fw->link);
  mavlink_msg_autopilot_version_pack_status(SYSID, COMPID, &m->tx_status, &m->tx_msg, caps, 0x00010000u,
                                            0u, 0u, 0u, zero8, zero8, zero8, 0u, 0u, 0u, zero18);
  (void)queue_msg(fw);
}

static void send_stream(twip_fw_t *fw, uint32_t k, uint32_t now)
{
  switch (k) {
  case S_HB: send_heartbeat(fw); break;
  case S_ATT: send_attitude(fw, now); break;
  case S_POS: send_position(fw, now); break;
  case S_SYS: send_sys_status(fw); break;
  case S_TRK: send_tracking(fw, now); break;
  case S_VER: send_version(fw); break;
  default: break;
  }
}

/* Stream of a message id, or -1. */
static int32_t stream_of_msgid(float id)
{
  if (!twip_finite(id)) {
    return -1;
  }
  if (id == (float)MAVLINK_MSG_ID_HEARTBEAT) return S_HB;
  if (id == (float)MAVLINK_MSG_ID_ATTITUDE) return S_ATT;
  if (id == (float)MAVLINK_MSG_ID_LOCAL_POSITION_NED) return S_POS;
  if (id == (float)MAVLINK_MSG_ID_SYS_STATUS) return S_SYS;
  if (id == (float)MAVLINK_MSG_ID_TWIP_TRACKING) return S_TRK;
  if (id == (float)MAVLINK_MSG_ID_AUTOPILOT_VERSION) return S_VER;
  return -1;
}

/* The rate parameter of a stream (for SET_MESSAGE_INTERVAL), or NULL. */
static const char *rate_param_of_stream(int32_t k)
{
  switch (k) {
  case S_ATT: return "TEL_ATT_HZ";
  case S_POS: return "TEL_POS_HZ";
  case S_SYS: return "TEL_SYS_HZ";
  case S_TRK: return "TEL_TRK_HZ";
  default: return NULL;
  }
}

/* The supervisor's notices (battery stages, overcurrent, brake-and-disarm) as STATUSTEXT. */
static void send_notices(twip_fw_t *fw)
{
  static const struct {
    uint8_t bit;
    uint8_t severity;
    const char *text;
  } k_notes[] = {
    {TWIP_SUP_NOTE_BATT_LOW, MAV_SEVERITY_WARNING, "Battery low"},
    {TWIP_SUP_NOTE_BATT_CRIT, MAV_SEVERITY_CRITICAL, "Battery critical"},
    {TWIP_SUP_NOTE_OVERCURRENT, MAV_SEVERITY_CRITICAL, "Motor overcurrent: braking to disarm"},
    {TWIP_SUP_NOTE_BRAKE_DISARM, MAV_SEVERITY_CRITICAL, "Failsafe: stopped and disarmed"},
    {TWIP_SUP_NOTE_TICK_STALL, MAV_SEVERITY_CRITICAL, "Clock fault: tick counter stalled, holding"},
    {TWIP_SUP_NOTE_TICK_JUMP, MAV_SEVERITY_CRITICAL, "Clock fault: tick counter jumped, holding"},
    {TWIP_SUP_NOTE_TICK_BACK, MAV_SEVERITY_CRITICAL, "Clock fault: tick counter went back, holding"},
  };
  const uint8_t n = twip_supervisor_take_notices(&fw->sup);
  if (n == 0u) { /* the usual tick */
    return;
  }
  for (uint32_t i = 0; i < sizeof k_notes / sizeof k_notes[0]; i++) {
    if ((n & k_notes[i].bit) != 0u) {
      send_text(fw, k_notes[i].severity, k_notes[i].text, "", "");
    }
  }
}

void twip_link_telemetry(twip_fw_t *fw, uint32_t now)
{
  twip_link_t *l = &fw->link;
  send_notices(fw);
  const twip_link_cfg_t *c = &fw->cfg.link;
  const float rate = fw->cfg.rate_hz;
  const float hz[TWIP_LINK_N_STREAMS] = {1.0f, c->tel_att_hz, c->tel_pos_hz, c->tel_sys_hz,
                                         c->tel_trk_hz, 0.0f};
  for (uint32_t k = 0; k < TWIP_LINK_N_STREAMS; k++) {
    bool due = false;
    if (hz[k] > 0.0f) {
      l->tel_acc[k] += hz[k] / rate;
      if (l->tel_acc[k] >= 1.0f) {
        l->tel_acc[k] -= 1.0f;
        if (l->tel_acc[k] >= 1.0f) {
          l->tel_acc[k] = 0.0f; /* never a burst after a rate change */
        }
        due = true;
      }
    }
    const uint8_t bit = (uint8_t)(1u << k);
    if ((l->oneshot_mask & bit) != 0u) {
      l->oneshot_mask = (uint8_t)(l->oneshot_mask & ~bit);
      due = true;
    }
    if (due) {
      send_stream(fw, k, now);
    }
  }
  if (l->param_streaming) {
    l->param_acc += c->param_hz / rate;
    uint32_t sent = 0u;
    while (l->param_acc >= 1.0f && l->param_streaming && sent < PARAM_STREAM_MAX_PER_TICK) {
      /* PARAM_VALUE is at most 37 bytes (50 signed): wait for room, and while
       * keyed for a free slot in the signing queue, instead of dropping one */
      if (tx_fits(l, MAVLINK_MSG_ID_PARAM_VALUE_LEN) == 0u) {
        break;
      }
      (void)send_param_value(fw, l->param_next);
      l->param_acc -= 1.0f;
      sent++;
      l->param_next++;
      if (l->param_next >= twip_param_count()) {
        l->param_streaming = false;
      }
    }
    if (l->param_acc > (float)PARAM_STREAM_MAX_PER_TICK) {
      l->param_acc = (float)PARAM_STREAM_MAX_PER_TICK;
    }
  }
}

/* ---- RX handlers ---------------------------------------------------------------- */
static bool for_us(uint8_t sys, uint8_t comp)
{
  return (sys == 0u || sys == SYSID) && (comp == 0u || comp == COMPID);
}

/* An integral float in [lo, hi]. */
static bool integral_in(float x, float lo, float hi)
{
  return twip_finite(x) && x >= lo && x <= hi && floorf(x) == x;
}

static void cmd_arm(twip_fw_t *fw, const mavlink_command_long_t *c, uint8_t *result, uint8_t *reason)
{
  if (!twip_finite(c->param1) || (c->param1 != 0.0f && c->param1 != 1.0f)) {
    *result = MAV_RESULT_DENIED;
    *reason = TWIP_REASON_BAD_PARAM;
    return;
  }
  if (c->param1 == 0.0f) {
    (void)twip_arm(fw, false);
    *result = MAV_RESULT_ACCEPTED;
    return;
  }
  if (!twip_get_armed(fw)) {
    const uint8_t why = twip_arm_check(fw);
    if (why != TWIP_REASON_NONE) {
      /* a failed start-up or calibration does not heal by waiting: DENIED */
      *result = (why == TWIP_REASON_IMU_BOOT_FAILED || why == TWIP_REASON_CAL_FAILED)
                    ? (uint8_t)MAV_RESULT_DENIED
                    : (uint8_t)MAV_RESULT_TEMPORARILY_REJECTED;
      *reason = why;
      return;
    }
  }
  if (twip_arm(fw, true) != TWIP_OK) {
    *result = MAV_RESULT_FAILED;
    *reason = TWIP_REASON_INTERNAL;
    return;
  }
  *result = MAV_RESULT_ACCEPTED;
}

static void set_mode_request(twip_fw_t *fw, float base_mode, float custom_mode, uint8_t *result,
                             uint8_t *reason)
{
  if (!integral_in(base_mode, 0.0f, 255.0f) ||
      (((uint32_t)base_mode) & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) == 0u ||
      !integral_in(custom_mode, 0.0f, (float)TWIP_MODE_MANUAL)) {
    *result = MAV_RESULT_DENIED;
    *reason = TWIP_REASON_BAD_PARAM;
    return;
  }
  const uint8_t mode = (uint8_t)custom_mode;
  const uint8_t why = twip_mode_check(fw, mode);
  if (why != TWIP_REASON_NONE) {
    *result = (why == TWIP_REASON_BAD_PARAM) ? (uint8_t)MAV_RESULT_DENIED
                                             : (uint8_t)MAV_RESULT_TEMPORARILY_REJECTED;
    *reason = why;
    return;
  }
  if (twip_set_mode(fw, mode) != TWIP_OK) {
    *result = MAV_RESULT_FAILED;
    *reason = TWIP_REASON_INTERNAL;
    return;
  }
  *result = MAV_RESULT_ACCEPTED;
}

static void cmd_message_interval(twip_fw_t *fw, const mavlink_command_long_t *c, uint8_t *result,
                                 uint8_t *reason)
{
  const char *name = rate_param_of_stream(stream_of_msgid(c->param1));
  const float us = c->param2;
  *result = MAV_RESULT_DENIED;
  *reason = TWIP_REASON_BAD_PARAM;
  if (name == NULL || !twip_finite(us)) {
    return;
  }
  const int32_t idx = twip_param_index_fw(fw, name);
  float hz = 0.0f;
  if (us == 0.0f) {
    if (idx < 0 || twip_param_default_fw(fw, (uint32_t)idx, &hz) != TWIP_OK) {
      return;
    }
  } else if (us > 0.0f) {
    hz = 1.0e6f / us;
  } else if (us != -1.0f) {
    return;
  }
  if (idx >= 0 && twip_param_write(fw, (uint32_t)idx, hz) == TWIP_OK) {
    *result = MAV_RESULT_ACCEPTED;
    *reason = TWIP_REASON_NONE;
  }
}

static void handle_command_long(twip_fw_t *fw, const mavlink_message_t *msg)
{
  mavlink_command_long_t c;
  mavlink_msg_command_long_decode(msg, &c);
  if (!for_us(c.target_system, c.target_component)) {
    fw->link.stats.drop_not_for_us++;
    return;
  }
  fw->link.stats.rx_handled++;
  uint8_t result = MAV_RESULT_UNSUPPORTED;
  uint8_t reason = TWIP_REASON_NONE;
  switch (c.command) {
  case MAV_CMD_COMPONENT_ARM_DISARM:
    cmd_arm(fw, &c, &result, &reason);
    break;
  case MAV_CMD_DO_SET_MODE:
    set_mode_request(fw, c.param1, c.param2, &result, &reason);
    break;
  case MAV_CMD_REQUEST_MESSAGE: {
    const int32_t k = stream_of_msgid(c.param1);
    if (k < 0) {
      result = MAV_RESULT_DENIED;
      reason = TWIP_REASON_BAD_PARAM;
    } else {
      fw->link.oneshot_mask = (uint8_t)(fw->link.oneshot_mask | (1u << (uint32_t)k));
      result = MAV_RESULT_ACCEPTED;
    }
    break;
  }
  case MAV_CMD_SET_MESSAGE_INTERVAL:
    cmd_message_interval(fw, &c, &result, &reason);
    break;
  case MAV_CMD_PREFLIGHT_CALIBRATION:
    /* param5 = 2, everything else 0: the level calibration (ATT_TRIM_Y) */
    if (c.param5 == 2.0f && c.param1 == 0.0f && c.param2 == 0.0f && c.param3 == 0.0f &&
        c.param4 == 0.0f && c.param6 == 0.0f && c.param7 == 0.0f) {
      const twip_status_t st = twip_level_calibrate(fw);
      result = (st == TWIP_OK) ? (uint8_t)MAV_RESULT_ACCEPTED : (uint8_t)MAV_RESULT_TEMPORARILY_REJECTED;
      reason = (st == TWIP_OK) ? (uint8_t)TWIP_REASON_NONE
               : twip_supervisor_armed(&fw->sup) ? (uint8_t)TWIP_REASON_NONE
                                                  : (uint8_t)TWIP_REASON_IMU_NOT_BOOTED;
    }
    break;
  default:
    break;
  }
  send_ack(fw, c.command, result, reason, msg->sysid, msg->compid);
  if (result == MAV_RESULT_TEMPORARILY_REJECTED || result == MAV_RESULT_DENIED) {
    static const char *const k_why[] = {"", ": attitude not ready", ": tilt too large",
                                        ": IMU failing", ": not armed", ": GCS link lost",
                                        ": bad parameter", ": internal", ": no position",
                                        ": IMU not booted", ": IMU boot failed",
                                        ": not calibrated", ": calibration failed",
                                        ": battery low", ": battery critical",
                                        ": motor overcurrent", ": UWB not calibrated",
                                        ": clock fault"};
    _Static_assert(sizeof k_why / sizeof k_why[0] == (size_t)TWIP_REASON_TICK_FAULT + 1u,
                   "a refusal reason without its text");
    const char *why = (reason < (uint8_t)(sizeof k_why / sizeof k_why[0])) ? k_why[reason] : "";
    const char *what = (c.command == MAV_CMD_COMPONENT_ARM_DISARM) ? "Arm/disarm refused"
                       : (c.command == MAV_CMD_DO_SET_MODE)        ? "Mode change refused"
                                                                   : "Command refused";
    send_text(fw, MAV_SEVERITY_WARNING, what, why, "");
  }
}

static void handle_command_int(twip_fw_t *fw, const mavlink_message_t *msg)
{
  mavlink_command_int_t c;
  mavlink_msg_command_int_decode(msg, &c);
  if (!for_us(c.target_system, c.target_component)) {
    fw->link.stats.drop_not_for_us++;
    return;
  }
  fw->link.stats.rx_handled++;
  send_ack(fw, c.command, MAV_RESULT_UNSUPPORTED, TWIP_REASON_NONE, msg->sysid, msg->compid);
}

static void handle_set_mode(twip_fw_t *fw, const mavlink_message_t *msg)
{
  mavlink_set_mode_t s;
  mavlink_msg_set_mode_decode(msg, &s);
  if (s.target_system != SYSID) {
    fw->link.stats.drop_not_for_us++;
    return;
  }
  fw->link.stats.rx_handled++;
  uint8_t result = MAV_RESULT_UNSUPPORTED;
  uint8_t reason = TWIP_REASON_NONE;
  set_mode_request(fw, (float)s.base_mode, (float)s.custom_mode, &result, &reason);
  /* SET_MODE has no ACK of its own; answer as for MAV_CMD_DO_SET_MODE */
  send_ack(fw, MAV_CMD_DO_SET_MODE, result, reason, msg->sysid, msg->compid);
}

/* NUL-terminated copy of a 16-char param_id. */
static void param_name(char out[TWIP_PARAM_NAME_MAX + 1], const char *id)
{
  memcpy(out, id, TWIP_PARAM_NAME_MAX);
  out[TWIP_PARAM_NAME_MAX] = '\0';
}

static void handle_param_set(twip_fw_t *fw, const mavlink_message_t *msg)
{
  mavlink_param_set_t p;
  mavlink_msg_param_set_decode(msg, &p);
  if (!for_us(p.target_system, p.target_component)) {
    fw->link.stats.drop_not_for_us++;
    return;
  }
  fw->link.stats.rx_handled++;
  char name[TWIP_PARAM_NAME_MAX + 1];
  param_name(name, p.param_id);
  const int32_t idx = twip_param_index_fw(fw, name);
  if (idx < 0) {
    fw->link.stats.param_unknown++;
    send_text(fw, MAV_SEVERITY_WARNING, "PARAM_SET unknown: ", name, "");
    return;
  }
  const twip_param_desc_t *d = twip_param_desc((uint32_t)idx);
  twip_status_t st = TWIP_ERR_TYPE;
  if (p.param_type == d->type || p.param_type == MAV_PARAM_TYPE_REAL32) {
    st = twip_param_write(fw, (uint32_t)idx, p.param_value);
  }
  if (st == TWIP_OK) {
    fw->link.stats.param_sets_accepted++;
  } else {
    fw->link.stats.param_sets_refused++;
    send_text(fw, MAV_SEVERITY_WARNING, name, " refused: ", twip_status_str(st));
  }
  (void)send_param_value(fw, (uint32_t)idx); /* the value now in force (unchanged if refused) */
}

static void handle_param_read(twip_fw_t *fw, const mavlink_message_t *msg)
{
  mavlink_param_request_read_t p;
  mavlink_msg_param_request_read_decode(msg, &p);
  if (!for_us(p.target_system, p.target_component)) {
    fw->link.stats.drop_not_for_us++;
    return;
  }
  fw->link.stats.rx_handled++;
  int32_t idx = p.param_index;
  if (idx < 0) {
    char name[TWIP_PARAM_NAME_MAX + 1];
    param_name(name, p.param_id);
    idx = twip_param_index_fw(fw, name);
  }
  if (idx < 0 || (uint32_t)idx >= twip_param_count()) {
    fw->link.stats.param_unknown++;
    return;
  }
  (void)send_param_value(fw, (uint32_t)idx);
}

static void handle_param_list(twip_fw_t *fw, const mavlink_message_t *msg)
{
  mavlink_param_request_list_t p;
  mavlink_msg_param_request_list_decode(msg, &p);
  if (!for_us(p.target_system, p.target_component)) {
    fw->link.stats.drop_not_for_us++;
    return;
  }
  fw->link.stats.rx_handled++;
  fw->link.param_streaming = true;
  fw->link.param_next = 0u;
  fw->link.param_acc = 1.0f; /* the first one goes out this tick */
}

static float joystick_axis(int16_t v)
{
  if (v == INT16_MAX) {
    return 0.0f; /* INT16_MAX marks an invalid axis */
  }
  const float f = (float)v / 1000.0f;
  return (f > 1.0f) ? 1.0f : ((f < -1.0f) ? -1.0f : f);
}

static void handle_manual_control(twip_fw_t *fw, const mavlink_message_t *msg, uint32_t now)
{
  mavlink_manual_control_t mc;
  mavlink_msg_manual_control_decode(msg, &mc);
  if (mc.target != SYSID && mc.target != 0u) {
    fw->link.stats.drop_not_for_us++;
    return;
  }
  twip_link_t *l = &fw->link;
  l->stats.rx_handled++;
  l->stats.manual_controls++;
  l->man_x = joystick_axis(mc.x);
  l->man_r = joystick_axis(mc.r);
  l->man_seen = true;
  l->man_tick = now;
}

static void handle_heartbeat(twip_fw_t *fw, const mavlink_message_t *msg, uint32_t now)
{
  twip_link_t *l = &fw->link;
  if (mavlink_msg_heartbeat_get_type(msg) != MAV_TYPE_GCS) {
    l->stats.rx_unhandled++;
    return;
  }
  l->stats.rx_handled++;
  l->stats.gcs_heartbeats++;
  l->gcs_seen = true;
  l->gcs_hb_tick = now;
}

/* SETUP_SIGNING: reaches here only correctly signed with the current key (an
 * unsigned one is refused in unsigned_frame(), a signed one in the factory state
 * is dropped as drop_signed). Disarmed only; never acknowledged with the key. */
static void handle_setup_signing(twip_fw_t *fw, const mavlink_message_t *msg)
{
  twip_link_t *l = &fw->link;
  mavlink_setup_signing_t s;
  mavlink_msg_setup_signing_decode(msg, &s);
  if (s.target_system != SYSID || (s.target_component != 0u && s.target_component != COMPID)) {
    l->stats.drop_not_for_us++;
    return;
  }
  l->stats.rx_handled++;
  if (twip_get_armed(fw) || !key_nonzero(s.secret_key) || s.initial_timestamp > TS_MAX) {
    l->stats.key_refused++;
    send_text(fw, MAV_SEVERITY_WARNING, "SETUP_SIGNING refused", twip_get_armed(fw) ? ": armed" : ": bad key",
              "");
    return;
  }
  install_key(mav(l), s.secret_key, s.initial_timestamp);
  memset(&s, 0, sizeof s); /* no copy of the key left on the stack */
  l->stats.key_changes++;
  send_text(fw, MAV_SEVERITY_NOTICE, "Signing key changed", "", ""); /* signed with the new key */
}

static void dispatch(twip_fw_t *fw, const mavlink_message_t *msg, uint32_t now)
{
  switch (msg->msgid) {
  case MAVLINK_MSG_ID_HEARTBEAT: handle_heartbeat(fw, msg, now); break;
  case MAVLINK_MSG_ID_COMMAND_LONG: handle_command_long(fw, msg); break;
  case MAVLINK_MSG_ID_COMMAND_INT: handle_command_int(fw, msg); break;
  case MAVLINK_MSG_ID_SET_MODE: handle_set_mode(fw, msg); break;
  case MAVLINK_MSG_ID_PARAM_SET: handle_param_set(fw, msg); break;
  case MAVLINK_MSG_ID_PARAM_REQUEST_READ: handle_param_read(fw, msg); break;
  case MAVLINK_MSG_ID_PARAM_REQUEST_LIST: handle_param_list(fw, msg); break;
  case MAVLINK_MSG_ID_MANUAL_CONTROL: handle_manual_control(fw, msg, now); break;
  case MAVLINK_MSG_ID_SETUP_SIGNING:
    if (twip_link_keyed(&fw->link)) {
      handle_setup_signing(fw, msg);
    } else {
      fw->link.stats.refused_unsigned_key++; /* no key to authorise a change with */
    }
    break;
  default: fw->link.stats.rx_unhandled++; break;
  }
}

/* An unsigned frame (good CRC, known id, sane length) while keyed: it changes
 * nothing. The allow-list is HEARTBEAT, counted only (it is not GCS presence:
 * an attacker's heartbeats must not hold off the failsafe); everything else is
 * dropped, the dangerous messages counted per kind. No reply is sent. */
static void unsigned_frame(twip_fw_t *fw, const mavlink_message_t *msg)
{
  twip_link_stats_t *s = &fw->link.stats;
  switch (msg->msgid) {
  case MAVLINK_MSG_ID_HEARTBEAT:
    s->unsigned_allowed++;
    return;
  case MAVLINK_MSG_ID_COMMAND_LONG: {
    const uint16_t cmd = mavlink_msg_command_long_get_command(msg);
    if (cmd == MAV_CMD_COMPONENT_ARM_DISARM) {
      s->refused_unsigned_arm++;
    } else if (cmd == MAV_CMD_DO_SET_MODE) {
      s->refused_unsigned_mode++;
    }
    break;
  }
  case MAVLINK_MSG_ID_SET_MODE: s->refused_unsigned_mode++; break;
  case MAVLINK_MSG_ID_PARAM_SET: s->refused_unsigned_param++; break;
  case MAVLINK_MSG_ID_MANUAL_CONTROL: s->refused_unsigned_manual++; break;
  case MAVLINK_MSG_ID_SETUP_SIGNING: s->refused_unsigned_key++; break;
  default: break;
  }
  s->unsigned_dropped++;
}

/* A received frame checked (or never needing a check): act on it. */
static void frame_accept(twip_fw_t *fw, const mavlink_message_t *msg, uint32_t now)
{
  fw->link.stats.rx_frames++;
  dispatch(fw, msg, now);
}

/* A frame the parser finished (OK or BAD_CRC: the generated parser never
 * checks signatures: mav_state_t): classify, then act on it or, signed
 * while keyed, start its check. A bad CRC is decided before anything about
 * signing, so it can never become OK (pymavlink#64/#1019: the parser keeps
 * BAD_CRC through the signature bytes, and we test the CRC verdict first). */
static void frame_done(twip_fw_t *fw, uint8_t framing, uint32_t now)
{
  twip_link_t *l = &fw->link;
  mav_state_t *m = mav(l);
  const mavlink_message_t *msg = &m->rx_msg;
  if (msg->magic != MAVLINK_STX) {
    l->stats.drop_v1++; /* no MAVLink 1 fallback, keyed or not (CVE-2020-10283) */
    return;
  }
  const mavlink_msg_entry_t *e = mavlink_get_msg_entry(msg->msgid);
  if (e == NULL) {
    l->stats.drop_unknown_msgid++;
    return;
  }
  if (framing == MAVLINK_FRAMING_BAD_CRC) {
    l->stats.drop_bad_crc++;
    return;
  }
  if (framing != MAVLINK_FRAMING_OK) {
    return;
  }
  const bool is_signed = (msg->incompat_flags & MAVLINK_IFLAG_SIGNED) != 0u;
  if (m->keyed == 0u && is_signed) {
    l->stats.drop_signed++; /* factory state: no key to check it with */
    return;
  }
  if (msg->len > e->max_msg_len) {
    l->stats.drop_bad_length++; /* before any hashing: a cheap reject */
    return;
  }
  if (m->keyed != 0u && !is_signed) {
    unsigned_frame(fw, msg);
    return;
  }
  if (m->keyed != 0u) {
    /* check it across the next ticks (sig_run); the parser waits meanwhile,
     * so rx_msg stays as it is and frames keep their order */
    m->rx_pending = 1u;
    m->rx_pending_tick = now;
    m->rx_job.stage = SIG_IDLE;
    return;
  }
  frame_accept(fw, msg, now);
}

/* ---- time-sliced signing and checking ------------------------------------------ */
/* The contiguous bytes of a job's input at offset off: the key first, then
 * the frame's signature input. RX: from rx_msg's fields (the 10 header bytes
 * from the magic byte on, as mavlink_signature_check() reads them, the
 * payload, the CRC, link id + timestamp). TX: from the TX ring, where the
 * frame awaiting its signature starts at `start`. */
static uint32_t sig_chunk(const twip_link_t *l, const mav_state_t *m, bool rx, uint32_t start, uint32_t off,
                          const uint8_t **p)
{
  if (off < TWIP_LINK_KEY_LEN) {
    *p = &m->signing.secret_key[off];
    return TWIP_LINK_KEY_LEN - off;
  }
  off -= TWIP_LINK_KEY_LEN;
  if (!rx) {
    const uint32_t pos = (start + off) % TWIP_LINK_TX_BUF;
    *p = &l->tx_buf[pos];
    return TWIP_LINK_TX_BUF - pos;
  }
  const mavlink_message_t *msg = &m->rx_msg;
  if (off < MAVLINK_NUM_HEADER_BYTES) {
    *p = &msg->magic + off;
    return MAVLINK_NUM_HEADER_BYTES - off;
  }
  off -= MAVLINK_NUM_HEADER_BYTES;
  if (off < msg->len) {
    *p = (const uint8_t *)_MAV_PAYLOAD(msg) + off;
    return msg->len - off;
  }
  off -= msg->len;
  if (off < 2u) {
    *p = &msg->ck[off];
    return 2u - off;
  }
  off -= 2u;
  *p = &msg->signature[off];
  return 7u - off;
}

/* One step of a job: exactly one SHA-256 compression. Feeds the input up to
 * the next 64-byte block (mavlink_sha256_update compresses a full block); when
 * the input is exhausted, the padding of mavlink_sha256_final_48() (0x80,
 * zeros, the 32-bit bit length at bytes 60..63), split so that a pad block
 * and the length block are compressed on different steps. Returns true when
 * the 48-bit result is in j->out. */
static bool sig_step(twip_link_t *l, mav_state_t *m, sig_job_t *j, bool rx, uint32_t start)
{
  if (j->stage == SIG_IDLE) {
    mavlink_sha256_init(&j->sha);
    j->fed = 0u;
    j->stage = SIG_FEED;
  }
  l->stats.sig_blocks++;
  if (j->stage == SIG_FEED) {
    if (j->fed < j->total) {
      const uint32_t to_block = 64u - (uint32_t)(j->fed % 64u);
      const uint32_t left = (uint32_t)j->total - j->fed;
      uint32_t want = (to_block < left) ? to_block : left;
      while (want > 0u) {
        const uint8_t *p = NULL;
        uint32_t n = sig_chunk(l, m, rx, start, j->fed, &p);
        n = (n < want) ? n : want;
        mavlink_sha256_update(&j->sha, p, n);
        j->fed = (uint16_t)(j->fed + n);
        want -= n;
      }
      if ((j->fed % 64u) == 0u) {
        return false; /* a full block: compressed by the update */
      }
    }
    /* all fed, the last block partial (no compression yet on this step) */
    uint32_t off = j->sha.sz % 64u;
    j->sha.u.save_bytes[off++] = 0x80u;
    if (off > 56u) {
      memset(&j->sha.u.save_bytes[off], 0, 64u - off);
      mavlink_sha256_calc(&j->sha);
      j->stage = SIG_LENGTH;
      memset(j->sha.u.save_bytes, 0, 60u);
      return false;
    }
    memset(&j->sha.u.save_bytes[off], 0, 60u - off);
    j->stage = SIG_LENGTH;
  }
  const uint32_t bits = j->sha.sz * 8u;
  j->sha.u.save_bytes[60] = (uint8_t)((bits >> 24) & 0xFFu);
  j->sha.u.save_bytes[61] = (uint8_t)((bits >> 16) & 0xFFu);
  j->sha.u.save_bytes[62] = (uint8_t)((bits >> 8) & 0xFFu);
  j->sha.u.save_bytes[63] = (uint8_t)(bits & 0xFFu);
  mavlink_sha256_calc(&j->sha);
  for (uint32_t i = 0; i < 6u; i++) {
    j->out[i] = (uint8_t)((j->sha.counter[i / 4u] >> (24u - 8u * (i % 4u))) & 0xFFu);
  }
  j->stage = SIG_IDLE;
  return true;
}

/* Our verdict on a correctly signed frame that the stream rules refuse for
 * being too far ahead (not a status of the generated library). */
#define SIG_AHEAD ((mavlink_signing_status_t)100)

static uint64_t stream_last(const mavlink_signing_streams_t *ss, uint32_t i)
{
  uint64_t last = 0u;
  for (uint32_t k = 0; k < 6u; k++) {
    last |= (uint64_t)ss->stream[i].timestamp_bytes[k] << (8u * k);
  }
  return last;
}

/* The replay rules of the generated mavlink_signature_check(), for a frame
 * whose signature matched: streams by (sysid, compid, link id), a new stream
 * accepted only within MAVLINK_SIGNING_TIMESTAMP_LIMIT (60 s) of our
 * timestamp, a known one only with a newer timestamp; our timestamp moves up
 * to the frame's. Two additions (docs/security.md, "Timestamp policy"):
 * once our timestamp is synchronised (ts_synced), a frame more than
 * ahead_units ahead of it is refused (SIG_AHEAD) and changes nothing; and a
 * new stream with the table full evicts the least recently used one
 * (stream[0]: the table is kept in order of use) instead of being refused,
 * provided it is newer than every timestamp evicted so far (evict_floor: an
 * evicted stream's captured frames are no new stream). Returns the verdict as
 * the generated code's last_status; *evicted is set when a stream was. */
static mavlink_signing_status_t sig_check_streams(mav_state_t *m, const mavlink_message_t *msg,
                                                  uint64_t ahead_units, bool *evicted)
{
  const uint8_t *psig = msg->signature;
  const uint8_t link_id = psig[0];
  uint64_t ts = 0u;
  for (uint32_t i = 0; i < 6u; i++) {
    ts |= (uint64_t)psig[1u + i] << (8u * i);
  }
  mavlink_signing_streams_t *ss = &m->streams;
  const uint32_t n = ss->num_signing_streams;
  uint32_t i = 0u;
  while (i < n && !(ss->stream[i].sysid == msg->sysid && ss->stream[i].compid == msg->compid &&
                    ss->stream[i].link_id == link_id)) {
    i++;
  }
  if (i == n) {
    if (ts + (uint64_t)MAVLINK_SIGNING_TIMESTAMP_LIMIT * 100000u < m->signing.timestamp) {
      return MAVLINK_SIGNING_STATUS_OLD_TIMESTAMP;
    }
    if (ts <= m->evict_floor) {
      return MAVLINK_SIGNING_STATUS_REPLAY;
    }
  } else if (ts <= stream_last(ss, i)) {
    return MAVLINK_SIGNING_STATUS_REPLAY;
  }
  if (m->ts_synced != 0u && ts > m->signing.timestamp + ahead_units) {
    return SIG_AHEAD;
  }
  /* accepted: the stream moves to the end (most recently used) */
  struct __mavlink_signing_stream e;
  if (i == n) {
    e.sysid = msg->sysid;
    e.compid = msg->compid;
    e.link_id = link_id;
    if (n >= MAVLINK_MAX_SIGNING_STREAMS) {
      const uint64_t gone = stream_last(ss, 0u);
      if (gone > m->evict_floor) {
        m->evict_floor = gone;
      }
      i = 0u; /* the least recently used one goes */
      *evicted = true;
    } else {
      ss->num_signing_streams++;
    }
  } else {
    e = ss->stream[i];
  }
  const uint32_t last = (uint32_t)ss->num_signing_streams - 1u;
  for (uint32_t k = i; k < last; k++) {
    ss->stream[k] = ss->stream[k + 1u];
  }
  memcpy(e.timestamp_bytes, psig + 1, 6);
  ss->stream[last] = e;
  if (ts > m->signing.timestamp) {
    m->signing.timestamp = ts;
  }
  m->ts_synced = 1u;
  return MAVLINK_SIGNING_STATUS_OK;
}

/* rx_msg's hash is done: the verdict, counted by reason, then act on it. */
static void rx_checked(twip_fw_t *fw, mav_state_t *m, uint32_t now)
{
  twip_link_t *l = &fw->link;
  const mavlink_message_t *msg = &m->rx_msg;
  m->rx_pending = 0u;
  const uint32_t waited = now - m->rx_pending_tick;
  if (waited > l->stats.sig_rx_wait_ticks_max) {
    l->stats.sig_rx_wait_ticks_max = waited;
  }
  bool evicted = false;
  const uint64_t ahead = (uint64_t)fw->cfg.link.sign_ahead_s * 100000u; /* 10 us units */
  const mavlink_signing_status_t v = (memcmp(m->rx_job.out, &msg->signature[7], 6) != 0)
                                         ? MAVLINK_SIGNING_STATUS_BAD_SIGNATURE
                                         : sig_check_streams(m, msg, ahead, &evicted);
  if (v != MAVLINK_SIGNING_STATUS_OK) {
    switch ((int)v) {
    case (int)MAVLINK_SIGNING_STATUS_REPLAY: l->stats.sig_replay++; break;
    case (int)MAVLINK_SIGNING_STATUS_OLD_TIMESTAMP: l->stats.sig_old++; break;
    case (int)SIG_AHEAD:
      l->stats.sig_ahead++;
      if (m->ahead_told == 0u) { /* once, until a signed frame is accepted again */
        m->ahead_told = 1u;
        send_text(fw, MAV_SEVERITY_WARNING, "Signing: timestamp too far ahead", "", "");
      }
      break;
    default: l->stats.sig_bad++; break;
    }
    return;
  }
  m->ahead_told = 0u;
  if (evicted) {
    l->stats.sig_evicted++;
  }
  l->stats.sig_ok++; /* OK while keyed is only ever a correctly signed, fresh frame */
  frame_accept(fw, msg, now);
}

/* The oldest frame awaiting its signature is hashed: write the 6 bytes into
 * the queue and let it be drained. */
static void tx_signed(twip_fw_t *fw, mav_state_t *m, uint32_t start)
{
  twip_link_t *l = &fw->link;
  const uint32_t len = m->sign_len[m->sign_head];
  for (uint32_t i = 0; i < 6u; i++) {
    l->tx_buf[(start + len - 6u + i) % TWIP_LINK_TX_BUF] = m->tx_job.out[i];
  }
  const uint32_t waited = fw->tick - m->sign_queued[m->sign_head];
  if (waited > l->stats.sig_tx_wait_ticks_max) {
    l->stats.sig_tx_wait_ticks_max = waited;
  }
  l->tx_hold -= len;
  m->sign_head = (uint8_t)((m->sign_head + 1u) % TWIP_LINK_SIGN_QUEUE);
  m->sign_n--;
}

/* Spend at most *steps SHA-256 compressions on the RX check and the TX
 * signatures, taking turns when both wait. Returns true when a received
 * frame's check finished (and the frame was acted on if it passed). */
static bool sig_run(twip_fw_t *fw, mav_state_t *m, uint32_t *steps, uint32_t now)
{
  twip_link_t *l = &fw->link;
  bool checked = false;
  while (*steps > 0u && (m->rx_pending != 0u || m->sign_n > 0u)) {
    const bool rx = m->rx_pending != 0u && (m->sign_n == 0u || m->turn_tx == 0u);
    m->turn_tx = rx ? 1u : 0u;
    (*steps)--;
    if (rx) {
      if (m->rx_job.stage == SIG_IDLE) {
        m->rx_job.total = (uint16_t)(TWIP_LINK_KEY_LEN + MAVLINK_NUM_HEADER_BYTES + m->rx_msg.len + 2u + 7u);
      }
      if (sig_step(l, m, &m->rx_job, true, 0u)) {
        rx_checked(fw, m, now);
        checked = true;
      }
    } else {
      const uint32_t start = (l->tx_head + l->tx_count - l->tx_hold) % TWIP_LINK_TX_BUF;
      if (m->tx_job.stage == SIG_IDLE) {
        /* everything up to the 6 hash bytes: header, payload, CRC, link id, timestamp */
        m->tx_job.total = (uint16_t)(TWIP_LINK_KEY_LEN + m->sign_len[m->sign_head] - 6u);
      }
      if (sig_step(l, m, &m->tx_job, false, start)) {
        tx_signed(fw, m, start);
      }
    }
  }
  return checked;
}

/* Advance our signing timestamp with the tick counter (10 us units). */
static void advance_timestamp(twip_fw_t *fw, mav_state_t *m, uint32_t now)
{
  if (!fw->have_tick) {
    m->sign_tick = now; /* the first step: the timestamp counts from here, whatever the counter */
  }
  if (tick_diff(now, m->sign_tick) > 0 && fw->cfg.rate_hz > 0.0f) { /* wrap-safe (tick.h) */
    /* via uint32_t: a float -> uint64_t conversion is libgcc's __aeabi_f2ulz,
     * which works in doubles on a Cortex-M4F (rate_hz >= 1: at most 1e5) */
    const uint64_t per_tick = (uint64_t)(uint32_t)(100000.0f / fw->cfg.rate_hz);
    const uint64_t add = (uint64_t)(now - m->sign_tick) * per_tick;
    m->signing.timestamp = (m->signing.timestamp + add > TS_MAX) ? TS_MAX : m->signing.timestamp + add;
  }
  m->sign_tick = now;
}

void twip_link_poll(twip_fw_t *fw, uint32_t now)
{
  twip_link_t *l = &fw->link;
  mav_state_t *m = mav(l);
  advance_timestamp(fw, m, now);
  /* the signature work first (a checked frame is acted on now); the parser
   * only when no received frame awaits its check and none was just acted on
   * (parsing the next one costs as much as the action: it waits a tick,
   * which costs no throughput, as its check takes two ticks or more anyway);
   * then what is left of the compressions */
  uint32_t steps = fw->cfg.link.sig_blocks;
  const bool acted = sig_run(fw, m, &steps, now);
  const uint32_t budget = (m->rx_pending != 0u || acted) ? 0u : fw->cfg.link.rx_budget;
  /* at most rx_frames_max frames are finished per tick (each may cost a
   * parameter re-initialisation and a signature check): the tick's cost stays
   * bounded under a flood, and the bytes after the last one wait for the next
   * tick (docs/target.md, the flood tick). The budget counts every byte fed to
   * the parser, rescanned ones too. */
  uint32_t frames = 0u;
  uint32_t n = 0u;
  if (budget > 0u && l->rx_count > 0u) { /* (an empty ring: no frame under way either) */
    /* the ring's bytes from head on: scan of them fed for the frame under way
     * (kept for its rescan), seen of them fed at least once; in locals (the
     * parser's stores could alias the fields), written back after the loop */
    uint32_t head = l->rx_head;
    uint32_t count = l->rx_count;
    uint32_t scan = l->rx_scan;
    uint32_t seen = l->rx_seen;
    const uint32_t count0 = count;
    const uint32_t seen0 = seen;
    /* a frame under way, every byte of it parsed, for longer than the timeout:
     * abandon it (a false start whose fake length waits for bytes that may not
     * come for seconds) and rescan its bytes after the start byte */
    if (scan > 0u && scan == count &&
        tick_diff(now, l->rx_start_tick) > (int32_t)(TWIP_LINK_RX_FRAME_TIMEOUT_S * fw->cfg.rate_hz)) {
      m->rx_status.parse_state = MAVLINK_PARSE_STATE_IDLE;
      l->stats.rx_frame_timeouts++;
      l->stats.rx_rescans++;
      head = (head + 1u) % TWIP_LINK_RX_BUF;
      count--;
      seen--;
      scan = 0u;
    }
    while (n < budget && scan < count && frames < fw->cfg.link.rx_frames_max && m->rx_pending == 0u) {
      n++;
      const uint8_t c = l->rx_buf[(head + scan) % TWIP_LINK_RX_BUF];
      scan++;
      const bool was_idle = m->rx_status.parse_state <= MAVLINK_PARSE_STATE_IDLE;
      /* the parser drops a frame with an unknown incompat bit silently and
       * resynchronises: count it here, where it decides */
      if (m->rx_status.parse_state == MAVLINK_PARSE_STATE_GOT_LENGTH &&
          (c & (uint8_t)~MAVLINK_IFLAG_MASK) != 0u) {
        l->stats.drop_incompat++;
      }
      const uint8_t r = mavlink_frame_char_buffer(&m->rx_work, &m->rx_status, c, &m->rx_msg, NULL);
      if (m->rx_status.parse_state > MAVLINK_PARSE_STATE_IDLE) {
        if (was_idle) {
          l->rx_start_tick = now;
        }
        continue; /* a frame under way: its bytes stay in the ring from its start byte on */
      }
      /* A signed frame with a bad CRC makes the generated parser return BAD_CRC
       * twice: at the second CRC byte (the signature still to come, rx_msg not yet
       * written: a stale frame) and after the 13 signature bytes. Only a frame the
       * parser has finished (back to IDLE) is classified, so it counts once and
       * is never judged on the previous frame's bytes (found by the regression
       * input bad_crc_signed, docs/security.md). */
      if (r != MAVLINK_FRAMING_INCOMPLETE) {
        frame_done(fw, r, now);
        frames++;
      }
      /* The rescan: a frame that ended without a good MAVLink 2 CRC (a bad
       * CRC, an unknown id, a MAVLink 1 frame, an impossible incompat byte)
       * may have been a false start byte in noise, its fake length swallowing
       * real frames: free only its start byte and feed the rest again. A frame
       * with a good CRC (whatever frame_done made of it) and bytes between
       * frames are freed. */
      const bool rescan = !was_idle && !(r == MAVLINK_FRAMING_OK && m->rx_msg.magic == MAVLINK_STX);
      const uint32_t drop = rescan ? 1u : scan;
      if (rescan) {
        l->stats.rx_rescans++;
      }
      if (scan > seen) {
        seen = scan;
      }
      head = (head + drop) % TWIP_LINK_RX_BUF;
      count -= drop;
      seen -= drop;
      scan = 0u;
    }
    if (scan > seen) {
      seen = scan;
    }
    /* bytes fed for the first time: those freed, and those newly seen of the
     * ones still kept; the rest of n were fed again by a rescan */
    const uint32_t first = (count0 - count) + seen - seen0;
    l->stats.rx_parsed_bytes += first;
    l->stats.rx_rescanned_bytes += n - first;
    l->rx_head = head;
    l->rx_count = count;
    l->rx_scan = scan;
    l->rx_seen = seen;
  }
  (void)sig_run(fw, m, &steps, now);
  l->stats.last_tick_parsed_bytes = n;
  if (n > l->stats.max_tick_parsed_bytes) {
    l->stats.max_tick_parsed_bytes = n;
  }
}

#endif /* TWIP_HAVE_MAVLINK */
