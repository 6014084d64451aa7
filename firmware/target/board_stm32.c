/**
 * @file board_stm32.c
 * @brief Register-level board layer of the STM32F405 target image (target.h).
 */
#include "target.h"
#include "stm32f405.h"

/* ---- clocks (RM0090 6.3.2 PLL: f = HSE / M * N / P) ---------------------- */
static twip_tgt_clock_t s_clk;

static bool wait_set(volatile uint32_t *reg, uint32_t mask)
{
  for (uint32_t i = 0; i < TWIP_TGT_SPIN_MAX; i++) {
    if ((*reg & mask) == mask) {
      return true;
    }
  }
  return false;
}

static void clock_init(twip_tgt_clock_t *clk)
{
  clk->sysclk_hz = 16000000u; /* HSI after reset */
  clk->apb1_hz = 16000000u;
  clk->tim_apb1_hz = 16000000u;
  clk->pll = false;
  RCC_CR |= RCC_CR_HSEON;
  if (!wait_set(&RCC_CR, RCC_CR_HSERDY)) {
    RCC_CR &= ~RCC_CR_HSEON;
    return;
  }
  /* HSE 8 MHz: M = 8, N = 336, P = 2 (168 MHz), Q = 7 (48 MHz), source HSE */
  RCC_PLLCFGR = 8u | (336u << 6) | (0u << 16) | (1u << 22) | (7u << 24);
  RCC_CR |= RCC_CR_PLLON;
  if (!wait_set(&RCC_CR, RCC_CR_PLLRDY)) {
    RCC_CR &= ~(RCC_CR_PLLON | RCC_CR_HSEON);
    return;
  }
  FLASH_ACR = FLASH_ACR_LATENCY_5WS | FLASH_ACR_PRFTEN | FLASH_ACR_ICEN | FLASH_ACR_DCEN;
  /* AHB /1, APB1 /4 (PPRE1 = 101), APB2 /2 (PPRE2 = 100), then switch to the PLL */
  RCC_CFGR = (5u << 10) | (4u << 13);
  RCC_CFGR |= RCC_CFGR_SW_PLL;
  for (uint32_t i = 0; i < TWIP_TGT_SPIN_MAX; i++) {
    if ((RCC_CFGR & RCC_CFGR_SWS_MASK) == RCC_CFGR_SWS_PLL) {
      clk->sysclk_hz = 168000000u;
      clk->apb1_hz = 42000000u;
      clk->tim_apb1_hz = 84000000u;
      clk->pll = true;
      return;
    }
  }
}

/* ---- GPIO ---------------------------------------------------------------- */
static void pin_af(uint32_t port, uint32_t pin, uint32_t af, bool open_drain)
{
  GPIO_MODER(port) = (GPIO_MODER(port) & ~(3u << (2u * pin))) | (GPIO_MODE_AF << (2u * pin));
  GPIO_OSPEEDR(port) |= 2u << (2u * pin);
  if (open_drain) {
    GPIO_OTYPER(port) |= 1u << pin;
    GPIO_PUPDR(port) = (GPIO_PUPDR(port) & ~(3u << (2u * pin))) | (1u << (2u * pin));
  }
  if (pin < 8u) {
    GPIO_AFRL(port) = (GPIO_AFRL(port) & ~(0xFu << (4u * pin))) | (af << (4u * pin));
  } else {
    const uint32_t p = pin - 8u;
    GPIO_AFRH(port) = (GPIO_AFRH(port) & ~(0xFu << (4u * p))) | (af << (4u * p));
  }
}

static void pin_out(uint32_t port, uint32_t pin)
{
  GPIO_MODER(port) = (GPIO_MODER(port) & ~(3u << (2u * pin))) | (GPIO_MODE_OUT << (2u * pin));
}

/* ---- I2C1, polled master (RM0090 27.3.3 master receiver) ---------------- */
static bool i2c_wait_sr1(uint32_t mask)
{
  for (uint32_t i = 0; i < TWIP_TGT_SPIN_MAX; i++) {
    const uint32_t sr1 = I2C_SR1(I2C1_BASE);
    if ((sr1 & (I2C_SR1_AF | I2C_SR1_BERR | I2C_SR1_ARLO)) != 0u) {
      I2C_SR1(I2C1_BASE) = 0u; /* rc_w0 error flags */
      return false;
    }
    if ((sr1 & mask) != 0u) {
      return true;
    }
  }
  return false;
}

static bool i2c_fail(void)
{
  I2C_CR1(I2C1_BASE) |= I2C_CR1_STOP;
  return false;
}

static bool i2c_start_addr(uint8_t dev, bool read)
{
  I2C_CR1(I2C1_BASE) |= I2C_CR1_START;
  if (!i2c_wait_sr1(I2C_SR1_SB)) {
    return false;
  }
  I2C_DR(I2C1_BASE) = (uint32_t)((uint32_t)dev << 1) | (read ? 1u : 0u);
  return i2c_wait_sr1(I2C_SR1_ADDR);
}

bool twip_tgt_i2c_write(void *user, uint8_t dev, uint8_t reg, const uint8_t *data, uint16_t len)
{
  (void)user;
  if (!i2c_start_addr(dev, false)) {
    return i2c_fail();
  }
  (void)I2C_SR2(I2C1_BASE); /* SR1 then SR2 read clears ADDR */
  I2C_DR(I2C1_BASE) = reg;
  for (uint16_t i = 0; i < len; i++) {
    if (!i2c_wait_sr1(I2C_SR1_TXE)) {
      return i2c_fail();
    }
    I2C_DR(I2C1_BASE) = data[i];
  }
  if (!i2c_wait_sr1(I2C_SR1_BTF)) {
    return i2c_fail();
  }
  I2C_CR1(I2C1_BASE) |= I2C_CR1_STOP;
  return true;
}

bool twip_tgt_i2c_read(void *user, uint8_t dev, uint8_t reg, uint8_t *data, uint16_t len)
{
  (void)user;
  if (len == 0u || !i2c_start_addr(dev, false)) {
    return i2c_fail();
  }
  (void)I2C_SR2(I2C1_BASE);
  I2C_DR(I2C1_BASE) = reg;
  if (!i2c_wait_sr1(I2C_SR1_BTF)) {
    return i2c_fail();
  }
  /* repeated START, address + R */
  I2C_CR1(I2C1_BASE) |= I2C_CR1_ACK;
  if (!i2c_start_addr(dev, true)) {
    return i2c_fail();
  }
  if (len == 1u) {
    I2C_CR1(I2C1_BASE) &= ~I2C_CR1_ACK; /* NACK the only byte, before ADDR is cleared */
  }
  (void)I2C_SR2(I2C1_BASE);
  for (uint16_t i = 0; i < len; i++) {
    if (i + 1u == len) {
      /* last byte: NACK it and request STOP before it is read (the simplified
       * ending of RM0090 27.3.3; at 400 kHz polled the byte-time margin is ample) */
      I2C_CR1(I2C1_BASE) &= ~I2C_CR1_ACK;
      I2C_CR1(I2C1_BASE) |= I2C_CR1_STOP;
    }
    if (!i2c_wait_sr1(I2C_SR1_RXNE)) {
      return i2c_fail();
    }
    data[i] = (uint8_t)I2C_DR(I2C1_BASE);
  }
  return true;
}

static void i2c_init(const twip_tgt_clock_t *clk)
{
  const uint32_t mhz = clk->apb1_hz / 1000000u;
  I2C_CR1(I2C1_BASE) = I2C_CR1_SWRST;
  I2C_CR1(I2C1_BASE) = 0u;
  I2C_CR2(I2C1_BASE) = mhz;                                  /* FREQ */
  I2C_CCR(I2C1_BASE) = I2C_CCR_FS | (clk->apb1_hz / (3u * 400000u)); /* fast mode, duty 2:1 */
  I2C_TRISE(I2C1_BASE) = mhz * 300u / 1000u + 1u;           /* 300 ns max rise */
  I2C_CR1(I2C1_BASE) = I2C_CR1_PE;
}

void twip_tgt_board_i2c(twip_board_t *board)
{
  board->i2c_write = twip_tgt_i2c_write;
  board->i2c_read = twip_tgt_i2c_read;
  board->delay_ms = twip_tgt_delay_ms;
  board->user = NULL;
}

void twip_tgt_delay_ms(void *user, uint32_t ms)
{
  (void)user;
  /* about 4 cycles per loop iteration */
  const uint32_t n = ms * (s_clk.sysclk_hz / 4000u);
  for (volatile uint32_t i = 0; i < n; i++) {
  }
}

/* ---- encoders (TIM3, TIM4 in encoder mode 3, RM0090 18.3.12) ------------ */
static void encoder_init(uint32_t tim)
{
  TIM_CCMR1(tim) = TIM_CCMR1_CC1S_TI1 | TIM_CCMR1_CC2S_TI2;
  TIM_CCER(tim) = 0u;
  TIM_SMCR(tim) = TIM_SMCR_SMS_ENC3;
  TIM_ARR(tim) = 0xFFFFu;
  TIM_CNT(tim) = 0u;
  TIM_CR1(tim) = TIM_CR1_CEN;
}

void twip_tgt_encoders(uint16_t *left, uint16_t *right)
{
  *left = (uint16_t)TIM_CNT(TIM3_BASE);
  *right = (uint16_t)TIM_CNT(TIM4_BASE);
}

/* ---- motor PWM (TIM2 CH1/CH2, PWM mode 1, 20 kHz) ----------------------- */
#define PWM_HZ 20000u

static void pwm_init(const twip_tgt_clock_t *clk)
{
  TIM_PSC(TIM2_BASE) = 0u;
  TIM_ARR(TIM2_BASE) = clk->tim_apb1_hz / PWM_HZ - 1u;
  TIM_CCMR1(TIM2_BASE) = TIM_CCMR1_OC1M_PWM1 | TIM_CCMR1_OC1PE | TIM_CCMR1_OC2M_PWM1 | TIM_CCMR1_OC2PE;
  TIM_CCR1(TIM2_BASE) = 0u;
  TIM_CCR2(TIM2_BASE) = 0u;
  TIM_CCER(TIM2_BASE) = TIM_CCER_CC1E | TIM_CCER_CC2E;
  TIM_EGR(TIM2_BASE) = TIM_EGR_UG;
  TIM_CR1(TIM2_BASE) = TIM_CR1_ARPE | TIM_CR1_CEN;
}

static uint32_t duty_of(float duty, uint32_t arr)
{
  float f = duty < 0.0f ? -duty : duty;
  if (!(f > 0.0f)) { /* NaN too */
    f = 0.0f;
  }
  if (f > 1.0f) {
    f = 1.0f;
  }
  return (uint32_t)(f * (float)arr + 0.5f);
}

void twip_tgt_motors(float duty_left, float duty_right)
{
  const uint32_t arr = TIM_ARR(TIM2_BASE);
  /* direction first (PC0 left, PC1 right: set = forward), then the duty */
  GPIO_BSRR(GPIOC_BASE) = (duty_left >= 0.0f) ? (1u << 0) : (1u << 16);
  GPIO_BSRR(GPIOC_BASE) = (duty_right >= 0.0f) ? (1u << 1) : (1u << 17);
  TIM_CCR1(TIM2_BASE) = duty_of(duty_left, arr);
  TIM_CCR2(TIM2_BASE) = duty_of(duty_right, arr);
}

/* ---- battery ADC (ADC1 IN4 on PA4, 480-cycle sampling, software start) ---- */
static void adc_init(void)
{
  ADC_SQR1(ADC1_BASE) = 0u;          /* one conversion */
  ADC_SQR3(ADC1_BASE) = 4u;          /* channel 4 */
  ADC_SMPR2(ADC1_BASE) = 7u << 12;   /* channel 4: 480 cycles (a divider's source impedance) */
  ADC_CR2(ADC1_BASE) = ADC_CR2_ADON;
  ADC_CR2(ADC1_BASE) = ADC_CR2_ADON | ADC_CR2_SWSTART;
}

bool twip_tgt_vbat(uint16_t *raw)
{
  if ((ADC_SR(ADC1_BASE) & ADC_SR_EOC) == 0u) {
    return false;
  }
  *raw = (uint16_t)(ADC_DR(ADC1_BASE) & 0x0FFFu); /* reading DR clears EOC */
  ADC_CR2(ADC1_BASE) = ADC_CR2_ADON | ADC_CR2_SWSTART;
  return true;
}

/* ---- UARTs ---------------------------------------------------------------- */
static void uart_init(uint32_t base, uint32_t pclk_hz, uint32_t baud)
{
  USART_BRR(base) = (pclk_hz + baud / 2u) / baud; /* OVER8 = 0: BRR = fck / baud */
  USART_CR1(base) = USART_CR1_UE | USART_CR1_TE | USART_CR1_RE | USART_CR1_RXNEIE;
}

/* USART2 TX: one chunk at a time, drained by the TXE interrupt. Written by the
 * tick (SysTick) and read by the USART2 handler: both run at the same NVIC
 * priority, so neither pre-empts the other. */
static uint8_t s_tx[TWIP_TGT_UART_TX_CHUNK];
static volatile uint32_t s_tx_n;
static volatile uint32_t s_tx_i;

void twip_tgt_uart_send(const uint8_t *data, uint32_t n)
{
  if (n > TWIP_TGT_UART_TX_CHUNK) {
    n = TWIP_TGT_UART_TX_CHUNK;
  }
  for (uint32_t i = 0; i < n; i++) {
    s_tx[i] = data[i];
  }
  s_tx_i = 0u;
  s_tx_n = n;
  if (n > 0u) {
    USART_CR1(USART2_BASE) |= USART_CR1_TXEIE;
  }
}

bool twip_tgt_uart_idle(void)
{
  return s_tx_i >= s_tx_n;
}

void USART2_IRQHandler(void)
{
  const uint32_t sr = USART_SR(USART2_BASE);
  if ((sr & (USART_SR_RXNE | USART_SR_ORE)) != 0u) {
    const uint8_t b = (uint8_t)USART_DR(USART2_BASE); /* SR then DR read clears ORE too */
    if ((sr & USART_SR_RXNE) != 0u) {
      twip_tgt_link_byte(b);
    }
  }
  if ((sr & USART_SR_TXE) != 0u && (USART_CR1(USART2_BASE) & USART_CR1_TXEIE) != 0u) {
    if (s_tx_i < s_tx_n) {
      USART_DR(USART2_BASE) = s_tx[s_tx_i];
      s_tx_i = s_tx_i + 1u;
    } else {
      USART_CR1(USART2_BASE) &= ~USART_CR1_TXEIE;
    }
  }
}

/* ---- UWB stub on USART3 (frame format in target.h) ----------------------- */
void twip_tgt_uwb_byte(twip_tgt_uwb_t *u, uint8_t b)
{
  if (u->n == 0u && b != 0xA5u) {
    return; /* hunt for the sync byte */
  }
  if (u->n < 4u) {
    u->buf[u->n++] = b;
    return;
  }
  u->n = 0u;
  const uint8_t x = (uint8_t)(u->buf[1] ^ u->buf[2] ^ u->buf[3]);
  if (x != b || u->buf[1] >= TWIP_UWB_N_ANCHORS) {
    u->n_bad_frames++;
    return;
  }
  const uint32_t mm = (uint32_t)u->buf[2] | ((uint32_t)u->buf[3] << 8);
  u->range_m[u->buf[1]] = (float)mm * 0.001f;
  u->new_mask = (uint8_t)(u->new_mask | (1u << u->buf[1]));
}

void twip_tgt_uwb_take(twip_tgt_uwb_t *u, twip_inputs_t *in)
{
  in->uwb_new_mask = u->new_mask;
  for (uint32_t i = 0; i < TWIP_UWB_N_ANCHORS; i++) {
    if ((u->new_mask & (1u << i)) != 0u) {
      in->uwb_range_m[i] = u->range_m[i];
    }
  }
  u->new_mask = 0u;
}

void USART3_IRQHandler(void)
{
  const uint32_t sr = USART_SR(USART3_BASE);
  if ((sr & (USART_SR_RXNE | USART_SR_ORE)) != 0u) {
    const uint8_t b = (uint8_t)USART_DR(USART3_BASE);
    if ((sr & USART_SR_RXNE) != 0u) {
      twip_tgt_uwb_rx_byte(b);
    }
  }
}

/* ---- init and the tick timer ---------------------------------------------- */
void twip_tgt_board_init(twip_tgt_clock_t *clk)
{
  clock_init(&s_clk);
  *clk = s_clk;
  RCC_AHB1ENR |= RCC_AHB1ENR_GPIOAEN | RCC_AHB1ENR_GPIOBEN | RCC_AHB1ENR_GPIOCEN;
  RCC_APB1ENR |= RCC_APB1ENR_TIM2EN | RCC_APB1ENR_TIM3EN | RCC_APB1ENR_TIM4EN |
                 RCC_APB1ENR_USART2EN | RCC_APB1ENR_USART3EN | RCC_APB1ENR_I2C1EN;
  RCC_APB2ENR |= RCC_APB2ENR_ADC1EN;
  (void)RCC_APB1ENR; /* read back: the clock is on before the first register access */
  (void)RCC_APB2ENR;
  pin_af(GPIOB_BASE, 8u, 4u, true);   /* I2C1 SCL */
  pin_af(GPIOB_BASE, 9u, 4u, true);   /* I2C1 SDA */
  pin_af(GPIOA_BASE, 6u, 2u, false);  /* TIM3 CH1 */
  pin_af(GPIOA_BASE, 7u, 2u, false);  /* TIM3 CH2 */
  pin_af(GPIOB_BASE, 6u, 2u, false);  /* TIM4 CH1 */
  pin_af(GPIOB_BASE, 7u, 2u, false);  /* TIM4 CH2 */
  pin_af(GPIOA_BASE, 0u, 1u, false);  /* TIM2 CH1 */
  pin_af(GPIOA_BASE, 1u, 1u, false);  /* TIM2 CH2 */
  pin_af(GPIOA_BASE, 2u, 7u, false);  /* USART2 TX */
  pin_af(GPIOA_BASE, 3u, 7u, false);  /* USART2 RX */
  pin_af(GPIOB_BASE, 10u, 7u, false); /* USART3 TX */
  pin_af(GPIOB_BASE, 11u, 7u, false); /* USART3 RX */
  pin_out(GPIOC_BASE, 0u);            /* left motor direction */
  pin_out(GPIOC_BASE, 1u);            /* right motor direction */
  GPIO_MODER(GPIOA_BASE) |= 3u << (2u * 4u); /* PA4 analog: the battery divider */
  i2c_init(&s_clk);
  encoder_init(TIM3_BASE);
  encoder_init(TIM4_BASE);
  pwm_init(&s_clk);
  adc_init();
  uart_init(USART2_BASE, s_clk.apb1_hz, 115200u);
  uart_init(USART3_BASE, s_clk.apb1_hz, 115200u);
}

void twip_tgt_start_tick(const twip_tgt_clock_t *clk)
{
  /* SysTick, USART2 and USART3 at the same priority (0x80): none pre-empts another */
  SCB_SHPR3 = (SCB_SHPR3 & 0x00FFFFFFu) | (0x80u << 24);
  NVIC_IPR_BYTE(IRQ_USART2) = 0x80u;
  NVIC_IPR_BYTE(IRQ_USART3) = 0x80u;
  NVIC_ISER(IRQ_USART2 / 32u) = 1u << (IRQ_USART2 % 32u);
  NVIC_ISER(IRQ_USART3 / 32u) = 1u << (IRQ_USART3 % 32u);
  /* DWT cycle counter, read around each tick (twip_tgt_tick_cycles in main.c) */
  DEMCR |= DEMCR_TRCENA;
  DWT_CYCCNT = 0u;
  DWT_CTRL |= DWT_CTRL_CYCCNTENA;
  SYST_RVR = clk->sysclk_hz / TWIP_TGT_TICK_HZ - 1u;
  SYST_CVR = 0u;
  SYST_CSR = SYST_CSR_CLKSOURCE | SYST_CSR_TICKINT | SYST_CSR_ENABLE;
}
