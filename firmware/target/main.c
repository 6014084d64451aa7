/**
 * @file main.c
 * @brief The twip target image: boot the MPU-6050 over I2C1, then run
 *        twip_step() from the 200 Hz SysTick interrupt.
 *
 * The firmware object and the board's buffers are the image's only static
 * state (caller-owned as everywhere: this file is the caller). The control tick
 * is the SysTick handler: I2C burst of the MPU-6050, encoder counters, the UWB
 * stub's new ranges, twip_step(), PWM, and the next chunk of link bytes for
 * USART2. The USART2 RX interrupt feeds twip_link_rx(); it runs at the same
 * priority as SysTick, so the link's ring buffer is never touched concurrently.
 */
#include "target.h"
#include "stm32f405.h"

static twip_fw_t s_fw;
static twip_inputs_t s_in;
static twip_outputs_t s_out;
static twip_tgt_uwb_t s_uwb;
static twip_tgt_clock_t s_clock;
static uint32_t s_tick;
/** DWT cycles of the last and the longest control tick (read with a debugger). */
volatile uint32_t twip_tgt_tick_cycles;
volatile uint32_t twip_tgt_tick_cycles_max;

void twip_tgt_link_byte(uint8_t b)
{
  (void)twip_link_rx(&s_fw, &b, 1u);
}

void twip_tgt_uwb_rx_byte(uint8_t b)
{
  twip_tgt_uwb_byte(&s_uwb, b);
}

void SysTick_Handler(void)
{
  const uint32_t c0 = DWT_CYCCNT;
  s_in.tick = ++s_tick;
  s_in.imu_ok = twip_tgt_i2c_read(NULL, TWIP_MPU_I2C_ADDR, TWIP_MPU_REG_ACCEL_XOUT_H, s_in.imu_burst,
                                  TWIP_IMU_BURST_LEN) ? 1u : 0u;
  twip_tgt_encoders(&s_in.enc_left, &s_in.enc_right);
  s_in.adc_vbat_valid = twip_tgt_vbat(&s_in.adc_vbat_raw) ? 1u : 0u;
  twip_tgt_uwb_take(&s_uwb, &s_in);
  (void)twip_step(&s_fw, &s_in, &s_out);
  twip_tgt_motors(s_out.duty_left, s_out.duty_right);
  if (twip_tgt_uart_idle()) {
    uint8_t chunk[TWIP_TGT_UART_TX_CHUNK];
    const uint32_t n = twip_link_tx(&s_fw, chunk, TWIP_TGT_UART_TX_CHUNK);
    twip_tgt_uart_send(chunk, n);
  }
  const uint32_t dc = DWT_CYCCNT - c0;
  twip_tgt_tick_cycles = dc;
  if (dc > twip_tgt_tick_cycles_max) {
    twip_tgt_tick_cycles_max = dc;
  }
}

int main(void)
{
  twip_tgt_board_init(&s_clock);
  /* the configuration is filled in the object's own scratch copy, where
   * twip_init validates it anyway: a twip_cfg_t (about 1 KiB) on main's stack
   * would be over the 1,024 B frame budget (docs/target.md) */
  twip_cfg_t *cfg = &s_fw.scratch_cfg;
  twip_cfg_defaults(cfg);
  cfg->rate_hz = (float)TWIP_TGT_TICK_HZ;
  if (twip_init(&s_fw, cfg) != TWIP_OK) {
    for (;;) {
    }
  }
  twip_board_t board;
  twip_tgt_board_i2c(&board);
  /* a failed start-up is recorded in s_fw.boot and refuses arming
   * (TWIP_REASON_IMU_BOOT_FAILED); the link still runs so a GCS can see why */
  (void)twip_imu_boot(&s_fw, &board);
  twip_tgt_start_tick(&s_clock);
  for (;;) {
    __asm__ volatile("wfi");
  }
}
