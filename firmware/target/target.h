/**
 * @file target.h
 * @brief The STM32F405 board layer of the target image: the same shape as the
 *        SIL's board (hil_sim): an I2C burst read of the MPU-6050, two timer
 *        counters in encoder mode, a UART for the Bluetooth module, PWM for the
 *        two motors and a UWB ranging input. Register level, no vendor HAL.
 *
 * Pins (STM32F405RG, LQFP64):
 *   I2C1  PB8 SCL / PB9 SDA (AF4), 400 kHz, MPU-6050 at 0x68
 *   TIM3  PA6 / PA7 (AF2) left encoder A/B, encoder mode 3, 16-bit CNT
 *   TIM4  PB6 / PB7 (AF2) right encoder A/B
 *   TIM2  PA0 CH1 / PA1 CH2 (AF1) left/right motor PWM, 20 kHz; PC0 / PC1 direction
 *   ADC1  PA4 (IN4, analog) battery voltage behind the BATT_VDIV divider, 12 bit
 *   USART2 PA2 TX / PA3 RX (AF7) Bluetooth module (HC-05 style SPP), 115200 8N1
 *   USART3 PB10 TX / PB11 RX (AF7) UWB ranging module -- a STUB, see below
 * Clock: HSE 8 MHz -> PLL 168 MHz (AHB 168, APB1 42, APB2 84 MHz); if the HSE
 * or the PLL never become ready (no crystal; QEMU has no RCC model) the part
 * stays on HSI 16 MHz and every divisor below follows the clock actually used.
 *
 * Every wait on a peripheral flag is bounded (TWIP_TGT_SPIN_MAX polls); a
 * timeout is a failed transaction, never a hang.
 *
 * UWB stub: the DWM1000-class tag module and its driver are not part of this
 * image. USART3 accepts a documented stand-in frame
 *   0xA5, anchor index (0..3), range in mm (uint16 little-endian), XOR of the 3 bytes before
 * and the board turns it into twip_inputs_t.uwb_range_m / uwb_new_mask.
 */
#ifndef TWIP_TARGET_H
#define TWIP_TARGET_H
#include <stdbool.h>
#include <stdint.h>
#include "twip/twip.h"

#define TWIP_TGT_SPIN_MAX 20000u
#define TWIP_TGT_TICK_HZ 200u
#define TWIP_TGT_UART_TX_CHUNK 64u

typedef struct {
  uint32_t sysclk_hz;
  uint32_t apb1_hz;       /**< peripheral clock of I2C1, USART2/3 */
  uint32_t tim_apb1_hz;   /**< timer clock of TIM2..TIM4 (2 x APB1 when APB1 is divided) */
  bool pll;               /**< true: 168 MHz from the PLL; false: HSI 16 MHz */
} twip_tgt_clock_t;

/** UWB stub frame parser state. */
typedef struct {
  uint8_t buf[4];
  uint8_t n;
  uint8_t new_mask;
  float range_m[TWIP_UWB_N_ANCHORS];
  uint32_t n_bad_frames;
} twip_tgt_uwb_t;

/** Clocks, GPIO, I2C1, TIM2/3/4, USART2/3. Returns the clock tree in use. */
void twip_tgt_board_init(twip_tgt_clock_t *clk);
/** The twip_board_t (board.h) of I2C1, for twip_imu_boot(). */
void twip_tgt_board_i2c(twip_board_t *board);
/** Polled I2C1 read of len bytes from reg (auto-increment); false on NACK/timeout. */
bool twip_tgt_i2c_read(void *user, uint8_t dev, uint8_t reg, uint8_t *data, uint16_t len);
/** Polled I2C1 register write. */
bool twip_tgt_i2c_write(void *user, uint8_t dev, uint8_t reg, const uint8_t *data, uint16_t len);
/** The raw 16-bit encoder counters (TIM3, TIM4 CNT). */
void twip_tgt_encoders(uint16_t *left, uint16_t *right);
/** The firmware's signed duties (twip_outputs_t.duty_*) to PWM and direction pins:
 *  |duty| of full scale, the sign on the direction pin. */
void twip_tgt_motors(float duty_left, float duty_right);
/** The battery ADC: true and the 12-bit result when the conversion started on the
 *  previous tick has finished (then the next one is started); false otherwise
 *  (never waits: the firmware then uses BATT_V_NOM, motor.h). */
bool twip_tgt_vbat(uint16_t *raw);
/** Feed one byte from USART3 into the UWB stub parser. */
void twip_tgt_uwb_byte(twip_tgt_uwb_t *u, uint8_t b);
/** Move the stub's new ranges into the inputs (and clear them). */
void twip_tgt_uwb_take(twip_tgt_uwb_t *u, twip_inputs_t *in);
/** Start the 200 Hz SysTick (the control tick) and the UART interrupts. */
void twip_tgt_start_tick(const twip_tgt_clock_t *clk);
/** Bytes to send: queued into USART2 (TXE interrupt drains them). */
void twip_tgt_uart_send(const uint8_t *data, uint32_t n);
/** true when the previous chunk has been sent. */
bool twip_tgt_uart_idle(void);
/** Busy-wait about ms milliseconds (twip_board_t.delay_ms). */
void twip_tgt_delay_ms(void *user, uint32_t ms);

/** main.c: a byte the USART2 interrupt received (fed to twip_link_rx). */
void twip_tgt_link_byte(uint8_t b);
/** main.c: a byte the USART3 interrupt received (fed to the UWB stub). */
void twip_tgt_uwb_rx_byte(uint8_t b);

/* Exception handlers (CMSIS names, referenced by the vector table). */
void Reset_Handler(void);
void Default_Handler(void);
void SysTick_Handler(void);
void USART2_IRQHandler(void);
void USART3_IRQHandler(void);

#endif /* TWIP_TARGET_H */
