/*
 * Host driver of the per-tick instruction counts (tools/target/report.py runs
 * it under valgrind --tool=callgrind --collect-atstart=no; docs/target.md).
 *
 * Built from the same CMake source list as the firmware (firmware/CMakeLists.txt,
 * option TWIP_TICKBENCH, host compiler, -O2). It initialises a firmware with its
 * defaults, boots the MPU-6050 through a fake I2C device, holds the vehicle
 * still and upright at the trajectory's start pose (UWB ranges from the default
 * anchors every 20 ticks) until the gyro calibration is done and the position
 * is initialised, arms, enters TRACK and runs 50 TRACK ticks. That state is
 * the base of every measured tick; each scenario starts from a copy of it
 * (twip_fw_t holds no pointers), so the scenarios are independent:
 *
 *   typical    no UWB range, no link byte, no telemetry frame due
 *   uwb1       one new UWB range (one EKF range update)
 *   uwb4       four new ranges (the least-squares fix + four EKF updates)
 *   mavlink    one complete PARAM_SET frame parsed (TEL_ATT_HZ, allowed while
 *              armed: applied, PARAM_VALUE echo queued) on the tick that
 *              queues the most telemetry frames
 *   combined   mavlink + four new ranges: every tick path at once, one frame
 *   worst      LINK_RX_BUDGET bytes of PARAM_SET frames (the most one tick
 *              parses) + four new ranges + the most telemetry frames
 *
 * and, with a signing key installed (every frame checked and signed, the
 * hashing time-sliced at LINK_SIG_BLOCKS SHA-256 compressions per tick), the
 * same two link inputs as *sequences*: every tick from the frames' arrival
 * until the last one is acted on and every reply and telemetry frame is
 * signed is measured (each tick with four new UWB ranges, the most costly
 * sensor path, so the maximum bounds every arrival pattern of the ranges),
 * with the arrival put 0..3 ticks before the busiest telemetry tick, so that
 * the tick acting on a frame also meets the most telemetry:
 *
 *   keyed_combined_jJ_tI   one signed PARAM_SET arriving J ticks before the
 *                          telemetry tick, tick I of its sequence
 *   keyed_worst_jJ_tI      LINK_RX_BUDGET bytes of signed PARAM_SETs, likewise
 *
 * (report.py takes the maximum of each family).
 *
 * Only twip_step() is counted: collection is toggled on just before the
 * measured call and off after it, then the counts are dumped under the
 * scenario's name (CALLGRIND_DUMP_STATS_AT). Without valgrind the client
 * requests are no-ops and the driver just runs. It exits non-zero when the
 * firmware does not get to TRACK or a scenario did not do what it says.
 *
 * The vehicle does not move in this driver (static, exact sensor inputs): the
 * counts are those of the code paths named above, not of a closed-loop run.
 */
#include <math.h>
#include <string.h>

#include "twip/twip.h"
#include <mavlink/twip/mavlink.h>

/* ---- output and measurement: host (stdio + callgrind client requests) or
 *      the QEMU image (semihosting + SysTick under -icount) ---------------- */
#ifdef TWIP_TICKBENCH_QEMU
/* ARM semihosting (SYS_WRITE0 = 0x04, SYS_EXIT = 0x18; "Semihosting for
 * AArch32 and AArch64", ARM DUI 0058 / IHI 0102): bkpt 0xAB on M-profile. */
static int32_t semihost(uint32_t op, const void *arg)
{
  register uint32_t r0 __asm__("r0") = op;
  register const void *r1 __asm__("r1") = arg;
  __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
  return (int32_t)r0;
}
static void out_str(const char *s) { (void)semihost(0x04u, s); }
static void out_u32(uint32_t v)
{
  char buf[12];
  int i = 11;
  buf[i] = '\0';
  do {
    buf[--i] = (char)('0' + (v % 10u));
    v /= 10u;
  } while (v != 0u && i > 0);
  out_str(&buf[i]);
}
static void qemu_exit(uint32_t code)
{
  /* r1 = ADP_Stopped_ApplicationExit (0x20026): QEMU exits with status 0;
   * ADP_Stopped_InternalError (0x20024): status 1 */
  (void)semihost(0x18u, (const void *)(uintptr_t)(code == 0u ? 0x20026u : 0x20024u));
}
#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
static uint32_t g_t0;
static uint32_t g_overhead;
static uint32_t g_counts;
#define MEASURE_BEGIN() (g_t0 = SYST_CVR)
#define MEASURE_END(name) (g_counts = ((g_t0 - SYST_CVR) & 0xFFFFFFu), report_counts(name))
static void report_counts(const char *name)
{
  if (name == NULL) {
    return;
  }
  out_str("qemu ");
  out_str(name);
  out_str(" systick ");
  out_u32(g_counts - g_overhead);
  out_str("\n");
}
#else
#include <stdio.h>
#if defined(__has_include)
#if __has_include(<valgrind/callgrind.h>)
#include <valgrind/callgrind.h>
#define HAVE_CALLGRIND 1
#endif
#endif
#ifndef HAVE_CALLGRIND
#define CALLGRIND_ZERO_STATS
#define CALLGRIND_TOGGLE_COLLECT
#define CALLGRIND_DUMP_STATS_AT(s) ((void)(s))
#endif
static void out_str(const char *s) { fputs(s, stdout); }
static void out_u32(uint32_t v) { printf("%lu", (unsigned long)v); }
#define MEASURE_BEGIN() do { CALLGRIND_ZERO_STATS; CALLGRIND_TOGGLE_COLLECT; } while (0)
#define MEASURE_END(name) do { CALLGRIND_TOGGLE_COLLECT; CALLGRIND_DUMP_STATS_AT(name); } while (0)
#endif

/* ---- a fake MPU-6050 on the I2C callbacks of board.h -------------------- */
typedef struct {
  uint8_t reg[128];
} fake_mpu_t;

static bool mpu_write(void *user, uint8_t dev, uint8_t reg, const uint8_t *data, uint16_t len)
{
  fake_mpu_t *m = user;
  if (dev != TWIP_MPU_I2C_ADDR) {
    return false;
  }
  for (uint16_t i = 0; i < len && reg + i < 128; i++) {
    uint8_t v = data[i];
    if (reg + i == TWIP_MPU_REG_PWR_MGMT_1 && (v & TWIP_MPU_PWR_RESET) != 0u) {
      memset(m->reg, 0, sizeof m->reg); /* reset: registers to their defaults */
      m->reg[TWIP_MPU_REG_WHO_AM_I] = TWIP_MPU_WHO_AM_I_VALUE;
      v = TWIP_MPU_PWR_SLEEP;
    }
    m->reg[reg + i] = v;
  }
  return true;
}

static bool mpu_read(void *user, uint8_t dev, uint8_t reg, uint8_t *data, uint16_t len)
{
  const fake_mpu_t *m = user;
  if (dev != TWIP_MPU_I2C_ADDR) {
    return false;
  }
  for (uint16_t i = 0; i < len; i++) {
    data[i] = (reg + i < 128) ? m->reg[reg + i] : 0u;
  }
  return true;
}

/* upright and still: +1 g on the sensor z axis at the configured ACCEL_FS */
static void still_burst(const twip_fw_t *fw, uint8_t b[TWIP_IMU_BURST_LEN])
{
  const int32_t one_g = 16384 >> fw->cfg.boot.accel_fs_sel;
  const int16_t v[7] = {0, 0, (int16_t)one_g, -3920 /* 25 degC: (25 - 36.53) x 340 */, 0, 0, 0};
  for (int i = 0; i < 7; i++) {
    b[2 * i] = (uint8_t)((uint16_t)v[i] >> 8);
    b[2 * i + 1] = (uint8_t)((uint16_t)v[i] & 0xFFu);
  }
}

static float g_pos[3];

static void set_ranges(const twip_fw_t *fw, twip_inputs_t *in, uint8_t mask)
{
  in->uwb_new_mask = mask;
  for (int i = 0; i < TWIP_UWB_N_ANCHORS; i++) {
    const float *a = fw->cfg.uwb.anchor_m[i];
    const float dx = g_pos[0] - a[0], dy = g_pos[1] - a[1], dz = g_pos[2] - a[2];
    in->uwb_range_m[i] = sqrtf(dx * dx + dy * dy + dz * dz);
  }
}

static twip_inputs_t g_in;
static twip_outputs_t g_out;
static uint32_t g_tick;

/* one unmeasured tick (uwb: all four anchors' ranges new) */
/* the UART drains the TX queue between ticks, as the board's USART2 does */
static void drain_tx(twip_fw_t *fw)
{
  static uint8_t sink[256];
  while (twip_link_tx(fw, sink, (uint32_t)sizeof sink) > 0u) {
  }
}

static void plain_tick(twip_fw_t *fw, bool uwb)
{
  drain_tx(fw);
  g_in.tick = ++g_tick;
  g_in.imu_ok = 1u;
  still_burst(fw, g_in.imu_burst);
  set_ranges(fw, &g_in, uwb ? 0xFu : 0u);
  (void)twip_step(fw, &g_in, &g_out);
}

static int fail(const char *what)
{
  out_str("tickbench: ");
  out_str(what);
  out_str("\n");
  return 1;
}

/* PARAM_SET TEL_ATT_HZ frame from the GCS (sysid 255); returns its length */
/* the ground station's signing state for the keyed scenarios (NULL: unsigned) */
static mavlink_signing_t g_gcs_signing;
static const uint8_t k_key[32] = {0x54, 0x57, 0x49, 0x50, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12,
                                  13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28};

static uint16_t param_set_frame(uint8_t *buf, uint8_t seq, float value)
{
  mavlink_message_t msg;
  mavlink_status_t *st = mavlink_get_channel_status(MAVLINK_COMM_0);
  st->current_tx_seq = seq;
  char id[16] = "TEL_ATT_HZ";
  mavlink_msg_param_set_pack(TWIP_LINK_GCS_SYSID, TWIP_LINK_GCS_COMPID, &msg, TWIP_LINK_SYSID,
                             TWIP_LINK_COMPID, id, value, MAV_PARAM_TYPE_REAL32);
  return mavlink_msg_to_send_buffer(buf, &msg);
}

static twip_fw_t g_base, g_work, g_probe;
static uint32_t g_base_tick;
static uint32_t g_tx0; /* tx_frames before the measured tick */

/* the first of the next 200 ticks (offset >= 1) queuing no telemetry frame
 * (want_max false) or the one queuing the most (want_max true) */
static uint32_t probe_tick(bool want_max)
{
  g_probe = g_base;
  uint32_t saved = g_tick;
  g_tick = g_base_tick;
  uint32_t best_k = 0, best_n = 0;
  for (uint32_t k = 1; k <= 200; k++) {
    const uint32_t before = g_probe.link.stats.tx_frames;
    plain_tick(&g_probe, false);
    const uint32_t n = g_probe.link.stats.tx_frames - before;
    if (!want_max && n == 0u) {
      best_k = k;
      break;
    }
    if (want_max && n > best_n) {
      best_n = n;
      best_k = k;
    }
  }
  g_tick = saved;
  return best_k;
}

/* step the work copy to the tick before offset k, then the measured tick */
static void measured(const char *name, uint32_t k, uint8_t uwb_mask, const uint8_t *rx, uint32_t n_rx)
{
  g_work = g_base;
  g_tick = g_base_tick;
  for (uint32_t i = 1; i < k; i++) {
    plain_tick(&g_work, false);
  }
  drain_tx(&g_work);
  if (n_rx > 0u) {
    (void)twip_link_rx(&g_work, rx, n_rx);
  }
  g_in.tick = ++g_tick;
  g_in.imu_ok = 1u;
  still_burst(&g_work, g_in.imu_burst);
  set_ranges(&g_work, &g_in, uwb_mask);
  g_tx0 = g_work.link.stats.tx_frames;
  MEASURE_BEGIN();
  (void)twip_step(&g_work, &g_in, &g_out);
  MEASURE_END(name);
}

/* "prefix_jJ_tI" in buf (no stdio in the QEMU image) */
static const char *seq_name(char *buf, const char *prefix, uint32_t j, uint32_t i)
{
  uint32_t n = 0;
  for (const char *p = prefix; *p != '\0' && n < 40u; p++) {
    buf[n++] = *p;
  }
  const char *mid[2] = {"_j", "_t"};
  const uint32_t v[2] = {j, i};
  for (int k = 0; k < 2; k++) {
    buf[n++] = mid[k][0];
    buf[n++] = mid[k][1];
    char d[10];
    int m = 0;
    uint32_t x = v[k];
    do {
      d[m++] = (char)('0' + (x % 10u));
      x /= 10u;
    } while (x != 0u && m < 10);
    while (m > 0) {
      buf[n++] = d[--m];
    }
  }
  buf[n] = '\0';
  return buf;
}

/* A keyed sequence: the bytes arrive j ticks before the telemetry tick k;
 * every tick is measured (with four new ranges) until the frames are acted on
 * and nothing awaits a signature or a check. */
#define SEQ_MAX_TICKS 120u
static int keyed_sequence(const char *name, uint32_t k, uint32_t j, const uint8_t *rx, uint32_t n_rx,
                          uint32_t want_frames)
{
  const uint32_t handled0 = g_base.link.stats.rx_handled;
  const uint32_t blocks0 = g_base.link.stats.sig_blocks;
  const uint32_t sigok0 = g_base.link.stats.sig_ok;
  g_work = g_base;
  g_tick = g_base_tick;
  for (uint32_t i = 1; i + j < k; i++) {
    plain_tick(&g_work, false);
  }
  drain_tx(&g_work);
  (void)twip_link_rx(&g_work, rx, n_rx);
  const uint32_t tx0 = g_work.link.stats.tx_frames;
  uint32_t t = 0;
  bool ok = true;
  bool done = false;
  static char nbuf[64];
  while (t < SEQ_MAX_TICKS && !done) {
    g_in.tick = ++g_tick;
    g_in.imu_ok = 1u;
    still_burst(&g_work, g_in.imu_burst);
    set_ranges(&g_work, &g_in, 0xFu);
    const char *nm = seq_name(nbuf, name, j, t);
    MEASURE_BEGIN();
    (void)twip_step(&g_work, &g_in, &g_out);
    MEASURE_END(nm);
    ok = ok && g_out.mode == TWIP_MODE_TRACK && g_out.status == TWIP_OK;
    drain_tx(&g_work); /* the UART takes what is signed */
    t++;
    twip_link_stats_t now;
    (void)twip_link_get_stats(&g_work, &now);
    done = now.rx_handled - handled0 >= want_frames && g_work.link.rx_count == 0u && now.sig_rx_pending == 0u &&
           now.sig_tx_pending == 0u;
  }
  const twip_link_stats_t *st = &g_work.link.stats;
  const uint32_t handled = st->rx_handled - handled0;
  ok = ok && done && handled == want_frames && st->sig_ok - sigok0 == want_frames;
  out_str(name);
  out_str("_j");
  out_u32(j);
  out_str(": ");
  out_u32(t);
  out_str(" ticks from arrival to the last signature, rx ");
  out_u32(n_rx);
  out_str(" bytes, signed frames checked and handled ");
  out_u32(handled);
  out_str(", tx frames signed ");
  out_u32(st->tx_frames - tx0);
  out_str(", SHA-256 blocks ");
  out_u32(st->sig_blocks - blocks0);
  out_str(" (LINK_SIG_BLOCKS ");
  out_u32(g_work.cfg.link.sig_blocks);
  out_str(")");
  out_str(ok ? ", as expected\n" : ", UNEXPECTED\n");
  return ok ? 0 : 1;
}

/* g_base booted, armed and in TRACK; keyed: a signing key installed over the
 * wired path before arming (every link frame then signed and checked) */
static int boot_base(bool keyed)
{
  static fake_mpu_t mpu;
  twip_cfg_t cfg;
  twip_cfg_defaults(&cfg);
  memset(&mpu, 0, sizeof mpu);
  g_tick = 0u;
  if (twip_init(&g_base, &cfg) != TWIP_OK) {
    return fail("twip_init failed");
  }
  if (keyed && twip_link_set_key(&g_base, k_key, 32u, 1000000u) != TWIP_OK) {
    return fail("twip_link_set_key refused");
  }
  float x, y, d;
  if (twip_get_start_pose(&g_base, &x, &y, &d) != TWIP_OK) {
    return fail("no start pose");
  }
  if (twip_param_write(&g_base, (uint32_t)twip_param_index("EST_YAW0"), d) != TWIP_OK) {
    return fail("EST_YAW0 refused");
  }
  g_pos[0] = x;
  g_pos[1] = y;
  g_pos[2] = g_base.cfg.ctrl.plant.r_m + g_base.cfg.tag_height_m;

  mpu.reg[TWIP_MPU_REG_WHO_AM_I] = TWIP_MPU_WHO_AM_I_VALUE;
  mpu.reg[TWIP_MPU_REG_PWR_MGMT_1] = TWIP_MPU_PWR_SLEEP;
  const twip_board_t board = {mpu_write, mpu_read, NULL, &mpu};
  if (twip_imu_boot(&g_base, &board) != TWIP_OK) {
    return fail("IMU boot failed");
  }
  const uint32_t n_boot = (uint32_t)(g_base.cfg.cal_time_s * g_base.cfg.rate_hz) + 200u;
  for (uint32_t i = 0; i < n_boot; i++) {
    plain_tick(&g_base, (g_tick % 20u) == 0u);
  }
  if (twip_arm(&g_base, true) != TWIP_OK) {
    out_str("arm refused: reason ");
    out_u32(twip_arm_check(&g_base));
    out_str("\n");
    return fail("arm refused");
  }
  if (twip_set_mode(&g_base, TWIP_MODE_TRACK) != TWIP_OK) {
    out_str("TRACK refused: reason ");
    out_u32(twip_mode_check(&g_base, TWIP_MODE_TRACK));
    out_str("\n");
    return fail("TRACK refused");
  }
  for (uint32_t i = 0; i < 50u; i++) {
    plain_tick(&g_base, false);
  }
  if (twip_get_mode(&g_base) != TWIP_MODE_TRACK) {
    return fail("left TRACK");
  }
  g_base_tick = g_tick;
  return 0;
}

/* one measured scenario and its sanity check (mode, status, frames acted on) */
static int scenario(const char *name, uint32_t k, uint8_t uwb, const uint8_t *rx, uint32_t n_rx,
                    uint32_t want_frames_in)
{
  const uint32_t handled0 = g_base.link.stats.rx_handled;
  measured(name, k, uwb, rx, n_rx);
  twip_link_stats_t st;
  (void)twip_link_get_stats(&g_work, &st);
  const uint32_t handled = st.rx_handled - handled0;
  const bool ok = g_out.mode == TWIP_MODE_TRACK && g_out.status == TWIP_OK && handled == want_frames_in;
  out_str(name);
  out_str(": tick ");
  out_u32(g_in.tick);
  out_str(", rx ");
  out_u32(n_rx);
  out_str(" bytes, frames handled ");
  out_u32(handled);
  out_str(", tx queued ");
  out_u32(st.tx_frames - g_tx0);
  out_str(" frames, uwb mask ");
  out_u32(uwb);
  out_str(", fix ");
  out_u32((g_out.flags & TWIP_FLAG_UWB_FIX) != 0u);
  out_str(ok ? ", as expected\n" : ", UNEXPECTED\n");
  return ok ? 0 : 1;
}

/* the flood: PARAM_SETs filling LINK_RX_BUDGET */
static uint32_t flood_frames(uint8_t *flood, uint32_t n_one, uint32_t *n_frames)
{
  uint32_t n_flood = 0;
  *n_frames = 0;
  const uint32_t budget = g_base.cfg.link.rx_budget;
  while (n_flood + n_one <= budget) {
    n_flood += param_set_frame(flood + n_flood, (uint8_t)(1u + *n_frames), 10.0f + (float)(*n_frames % 5u));
    (*n_frames)++;
  }
  return n_flood;
}

static int bench(void)
{
  if (boot_base(false) != 0) {
    return 1;
  }

  /* the link frames */
  static uint8_t one[MAVLINK_MAX_PACKET_LEN];
  const uint16_t n_one = param_set_frame(one, 0u, 12.0f);
  static uint8_t flood[TWIP_LINK_RX_BUF];
  uint32_t n_frames = 0;
  const uint32_t n_flood = flood_frames(flood, n_one, &n_frames);

  const uint32_t k_quiet = probe_tick(false);
  const uint32_t k_tel = probe_tick(true);
  if (k_quiet == 0u || k_tel == 0u) {
    return fail("no quiet / telemetry tick found");
  }
  int rc = 0;
  const struct {
    const char *name;
    uint32_t k;
    uint8_t uwb;
    const uint8_t *rx;
    uint32_t n_rx;
    uint32_t want_frames_in;
  } sc[] = {
    {"typical", k_quiet, 0u, NULL, 0u, 0u},
    {"uwb1", k_quiet, 0x1u, NULL, 0u, 0u},
    {"uwb4", k_quiet, 0xFu, NULL, 0u, 0u},
    {"mavlink", k_tel, 0u, one, n_one, 1u},
    {"combined", k_tel, 0xFu, one, n_one, 1u},
    /* the firmware finishes at most LINK_RX_FRAMES frames per tick; the rest waits */
    {"worst", k_tel, 0xFu, flood, n_flood,
     (n_frames < g_base.cfg.link.rx_frames_max) ? n_frames : g_base.cfg.link.rx_frames_max},
  };
  for (size_t i = 0; i < sizeof sc / sizeof sc[0]; i++) {
    rc |= scenario(sc[i].name, sc[i].k, sc[i].uwb, sc[i].rx, sc[i].n_rx, sc[i].want_frames_in);
  }

  /* keyed: the same frame and flood ticks with a signing key installed, every
   * frame signed by the ground station (checked by the firmware) and every
   * frame the firmware sends signed */
  if (boot_base(true) != 0) {
    return 1;
  }
  memset(&g_gcs_signing, 0, sizeof g_gcs_signing);
  g_gcs_signing.flags = MAVLINK_SIGNING_FLAG_SIGN_OUTGOING;
  g_gcs_signing.link_id = 0u;
  g_gcs_signing.timestamp = twip_link_sign_timestamp(&g_base) + 1000u;
  memcpy(g_gcs_signing.secret_key, k_key, sizeof k_key);
  mavlink_get_channel_status(MAVLINK_COMM_0)->signing = &g_gcs_signing;
  static uint8_t one_k[MAVLINK_MAX_PACKET_LEN];
  static uint8_t flood_k[TWIP_LINK_RX_BUF];
  const uint16_t n_one_k = param_set_frame(one_k, 0u, 12.0f);
  uint32_t n_frames_k = 0;
  const uint32_t n_flood_k = flood_frames(flood_k, n_one_k, &n_frames_k);
  mavlink_get_channel_status(MAVLINK_COMM_0)->signing = NULL;
  const uint32_t k_tel_k = probe_tick(true);
  if (k_tel_k == 0u) {
    return fail("no telemetry tick found (keyed)");
  }
  if (k_tel_k < 5u) {
    return fail("telemetry tick too early for the keyed sequences");
  }
  for (uint32_t j = 0; j < 4u; j++) {
    rc |= keyed_sequence("keyed_combined", k_tel_k, j, one_k, n_one_k, 1u);
  }
  for (uint32_t j = 0; j < 4u; j++) {
    rc |= keyed_sequence("keyed_worst", k_tel_k, j, flood_k, n_flood_k, n_frames_k);
  }
  return rc;
}

#ifdef TWIP_TICKBENCH_QEMU
void SysTick_Handler(void);
void SysTick_Handler(void) {}
int main(void);
int main(void)
{
  /* SysTick free-running from the processor clock, no interrupt */
  SYST_RVR = 0xFFFFFFu;
  SYST_CVR = 0u;
  SYST_CSR = 5u; /* CLKSOURCE | ENABLE */
  MEASURE_BEGIN();
  MEASURE_END(NULL);
  g_overhead = g_counts;
  out_str("qemu overhead systick ");
  out_u32(g_overhead);
  out_str("\n");
  /* calibration: 10,000 iterations of a 2-instruction loop = 20,000 instructions */
  uint32_t n = 10000u;
  MEASURE_BEGIN();
  __asm__ volatile("1: subs %0, %0, #1\n\tbne 1b" : "+r"(n) : : "cc");
  MEASURE_END("calib20000");
  const int rc = bench();
  out_str(rc == 0 ? "qemu done\n" : "qemu FAILED\n");
  qemu_exit((uint32_t)rc);
  for (;;) {
  }
}
#else
int main(void)
{
  return bench();
}
#endif
