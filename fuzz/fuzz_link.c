/**
 * @file fuzz_link.c
 * @brief libFuzzer harness of the firmware's link RX path: parser, signing,
 *        command handling and the parameter table, through the public API only
 *        (twip_link_rx + twip_step with sane sensor inputs).
 *
 * Input: byte 0 chooses the configuration and the slicing,
 *   cfg = b0 % 3: 0 factory (no key), 1 keyed with FUZZ_KEY (the key the seed
 *   corpus is signed with, fuzz/make_corpus.py), 2 keyed with another key the
 *   fuzzer does not know (nothing may change at all);
 *   slice = 8 + (b0 / 3) % 85 bytes are fed per control tick.
 * The rest is the byte stream the link delivers. After the bytes, ticks run
 * until the RX ring is empty (at least one).
 *
 * Invariants (abort() on violation, libFuzzer reports it as a crash):
 *  - every twip_step returns, its torques are finite, zero while disarmed;
 *  - every parameter is finite and within its table range;
 *  - the mode is IDLE/BALANCE/TRACK/MANUAL; armed only after an accepted
 *    command (cmd_accepted > 0 and a frame passed: rx_frames > 0);
 *  - cfg 1 and 2, when no correctly signed frame was accepted (sig_ok did not
 *    grow): not armed, IDLE, every parameter at its pre-input value, the key
 *    unchanged, no frame acted on, no heartbeat counted as GCS presence.
 *    (cfg 2's key is "unknown" only to a real attacker: libFuzzer's CMP
 *    feedback reads the expected signature out of the memcmp and forges
 *    frames within minutes, so cfg 2 is held to the same rule as cfg 1;
 *    docs/security.md.)
 *  - cfg 0: still no key; cfg 1: the key changed only if key_changes grew;
 *  - every byte fed was consumed by the parser, none lost, and no received
 *    signed frame is left waiting for its check (time-sliced signing);
 *  - every TX drain is whole MAVLink 2 frames: signed ones only in cfg 1 and
 *    2 (a frame awaiting its signature is never drained), unsigned in cfg 0.
 *
 * The firmware objects are warmed up once (IDLE, attitude and UWB position
 * valid, so arming and TRACK are reachable) and copied per input.
 */
#include "twip/twip.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The corpus key: bytes 1..32 (fuzz/make_corpus.py KEY). */
static const uint8_t FUZZ_KEY[32] = {1,  2,  3,  4,  5,  6,  7,  8,  9,  10, 11, 12, 13, 14, 15, 16,
                                     17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29, 30, 31, 32};
static const uint8_t OTHER_KEY[32] = {0xA5, 0x5A, 0xC3, 0x3C, 0x0F, 0xF0, 0x96, 0x69, 0x11, 0x22, 0x33,
                                      0x44, 0x55, 0x66, 0x77, 0x88, 0x99, 0xAA, 0xBB, 0xCC, 0xDD, 0xEE,
                                      0xFF, 0x01, 0x10, 0x20, 0x30, 0x40, 0x50, 0x60, 0x70, 0x80};

#define WARM_TICKS 200u
#define N_CFG 3

static twip_fw_t g_template[N_CFG];
static uint32_t g_tick0;
static twip_fw_t g_fw;
static float g_params0[N_CFG][512];
static uint64_t g_key0[N_CFG];

static void check_at(int ok, int line, const char *what)
{
  if (!ok) {
    fprintf(stderr, "fuzz_link.c:%d: invariant broken: %s\n", line, what);
    abort();
  }
}
#define check(x) check_at((x) ? 1 : 0, __LINE__, #x)

static void inputs_at(const twip_fw_t *fw, twip_inputs_t *in, uint32_t tick)
{
  memset(in, 0, sizeof *in);
  in->tick = tick;
  in->imu_ok = 1u;
  /* upright and still: acc z = +1 g at ±4 g (8192 LSB/g), big-endian, 25 °C */
  const int16_t az = 8192;
  const int16_t temp = (int16_t)((25.0f - 36.53f) * 340.0f);
  in->imu_burst[4] = (uint8_t)((uint16_t)az >> 8);
  in->imu_burst[5] = (uint8_t)((uint16_t)az & 0xFFu);
  in->imu_burst[6] = (uint8_t)((uint16_t)temp >> 8);
  in->imu_burst[7] = (uint8_t)((uint16_t)temp & 0xFFu);
  if (tick % 20u == 0u) {
    /* ranges of a tag at the origin, 0.19 m up (the default anchors) */
    for (uint32_t i = 0; i < TWIP_UWB_N_ANCHORS; i++) {
      const float dx = fw->cfg.uwb.anchor_m[i][0];
      const float dy = fw->cfg.uwb.anchor_m[i][1];
      const float dz = fw->cfg.uwb.anchor_m[i][2] - 0.19f;
      in->uwb_range_m[i] = sqrtf(dx * dx + dy * dy + dz * dz);
    }
    in->uwb_new_mask = 0x0Fu;
  }
}

static void step_checked(twip_fw_t *fw, uint32_t tick)
{
  twip_inputs_t in;
  twip_outputs_t out;
  inputs_at(fw, &in, tick);
  memset(&out, 0, sizeof out);
  (void)twip_step(fw, &in, &out);
  check(isfinite(out.tau_left_nm) && isfinite(out.tau_right_nm));
  if (!twip_get_armed(fw)) {
    check(out.tau_left_nm == 0.0f && out.tau_right_nm == 0.0f);
  }
}

static void read_params(const twip_fw_t *fw, float *v)
{
  const uint32_t n = twip_param_count();
  check(n <= 512u);
  for (uint32_t i = 0; i < n; i++) {
    check(twip_param_read(fw, i, &v[i]) == TWIP_OK);
  }
}

/* A drain is whole frames, all signed (keyed) or all unsigned. */
static void check_drain(const uint8_t *b, uint32_t n, int keyed)
{
  uint32_t i = 0u;
  while (i < n) {
    check(b[i] == 0xFDu && i + 12u <= n);
    const uint32_t len = 12u + b[i + 1u] + (keyed ? 13u : 0u);
    check(b[i + 2u] == (keyed ? 1u : 0u));
    check(i + len <= n);
    i += len;
  }
}

int LLVMFuzzerInitialize(int *argc, char ***argv);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
  (void)argc;
  (void)argv;
  for (uint32_t c = 0; c < N_CFG; c++) {
    twip_cfg_t cfg;
    twip_cfg_defaults(&cfg);
    cfg.imu_boot_req = 0u; /* the board configured the IMU itself */
    twip_fw_t *fw = &g_template[c];
    check(twip_init(fw, &cfg) == TWIP_OK);
    if (c == 1u) {
      check(twip_link_set_key(fw, FUZZ_KEY, 32u, 0u) == TWIP_OK);
    } else if (c == 2u) {
      check(twip_link_set_key(fw, OTHER_KEY, 32u, 0u) == TWIP_OK);
    }
    for (uint32_t k = 0; k < WARM_TICKS; k++) {
      step_checked(fw, k);
    }
    check(twip_arm_check(fw) == TWIP_REASON_NONE); /* arming is reachable */
    uint8_t drain[TWIP_LINK_TX_BUF];
    (void)twip_link_tx(fw, drain, (uint32_t)sizeof drain);
    read_params(fw, g_params0[c]);
    check(twip_link_key_id(fw, &g_key0[c]) == TWIP_OK);
  }
  g_tick0 = WARM_TICKS;
  return 0;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
  if (size < 1u) {
    return 0;
  }
  const uint32_t c = (uint32_t)data[0] % N_CFG;
  const uint32_t slice = 8u + ((uint32_t)data[0] / N_CFG) % 85u;
  data++;
  size--;
  memcpy(&g_fw, &g_template[c], sizeof g_fw);
  twip_fw_t *fw = &g_fw;
  twip_link_stats_t s0;
  check(twip_link_get_stats(fw, &s0) == TWIP_OK);
  uint32_t tick = g_tick0;
  uint8_t drain[TWIP_LINK_TX_BUF];
  size_t off = 0u;
  uint32_t fed = 0u;
  while (off < size) {
    const size_t n = (size - off < slice) ? size - off : slice;
    fed += twip_link_rx(fw, data + off, (uint32_t)n);
    off += n;
    step_checked(fw, tick++);
    check_drain(drain, twip_link_tx(fw, drain, (uint32_t)sizeof drain), c != 0u);
  }
  /* signed frames are checked at LINK_SIG_BLOCKS compressions per tick (2..5
   * ticks each, sharing them with the TX signatures): room for a full ring */
  for (uint32_t k = 0; k < 3u + TWIP_LINK_RX_BUF / 2u; k++) {
    step_checked(fw, tick++);
    check_drain(drain, twip_link_tx(fw, drain, (uint32_t)sizeof drain), c != 0u);
    twip_link_stats_t s;
    check(twip_link_get_stats(fw, &s) == TWIP_OK);
    if (s.rx_parsed_bytes - s0.rx_parsed_bytes == fed && s.sig_rx_pending == 0u) {
      break;
    }
  }

  twip_link_stats_t s;
  check(twip_link_get_stats(fw, &s) == TWIP_OK);
  check(s.rx_parsed_bytes - s0.rx_parsed_bytes == fed); /* nothing stuck, nothing lost */
  check(s.sig_rx_pending == 0u);
  check(s.rx_bytes - s0.rx_bytes == fed);

  /* parameters finite and in range */
  float v[512];
  read_params(fw, v);
  for (uint32_t i = 0; i < twip_param_count(); i++) {
    const twip_param_desc_t *d = twip_param_desc(i);
    check(d != NULL && isfinite(v[i]) && v[i] >= d->min && v[i] <= d->max);
  }
  const uint8_t mode = twip_get_mode(fw);
  check(mode == TWIP_MODE_IDLE || mode == TWIP_MODE_BALANCE || mode == TWIP_MODE_TRACK ||
        mode == TWIP_MODE_MANUAL);
  if (mode != TWIP_MODE_IDLE) {
    check(twip_get_armed(fw));
  }
  if (twip_get_armed(fw)) {
    check(s.cmd_accepted > s0.cmd_accepted && s.rx_frames > s0.rx_frames);
  }
  uint64_t key = 0u;
  check(twip_link_key_id(fw, &key) == TWIP_OK);
  if (c == 0u) {
    check(key == 0u && s.keyed == 0u && s.sig_ok == 0u);
  } else {
    check(s.keyed == 1u && key != 0u);
    if (s.key_changes == s0.key_changes) {
      check(key == g_key0[c]);
    }
  }
  if (c != 0u && s.sig_ok == s0.sig_ok) {
    /* keyed, and no correctly signed frame got in: nothing changed at all */
    check(!twip_get_armed(fw) && mode == TWIP_MODE_IDLE);
    check(s.rx_frames == s0.rx_frames && s.key_changes == s0.key_changes && key == g_key0[c]);
    check(s.cmd_accepted == s0.cmd_accepted && s.param_sets_accepted == s0.param_sets_accepted &&
          s.manual_controls == s0.manual_controls && s.gcs_heartbeats == s0.gcs_heartbeats);
    for (uint32_t i = 0; i < twip_param_count(); i++) {
      check(v[i] == g_params0[c][i]);
    }
  }
  return 0;
}
