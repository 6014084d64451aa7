/**
 * @file stm32f405.h
 * @brief Hand-written register definitions of the few STM32F405 peripherals
 *        the target image uses (no vendor HAL, no CMSIS device header).
 *
 * Sources: RM0090 rev 19 "STM32F405/415, STM32F407/417, STM32F427/437 and
 * STM32F429/439 reference manual": memory map table 1 (section 2.3),
 * RCC registers 7.3, FLASH_ACR 3.9.1, GPIO 8.4, general-purpose timers
 * TIM2..TIM5 18.4, I2C 27.6, USART 30.6; the vector table is table 61
 * (section 12.2, STM32F405/407 vector positions). Cortex-M4 core registers
 * (SysTick, SCB.CPACR, NVIC, DWT) from the ARMv7-M Architecture Reference
 * Manual (DDI 0403E, B3.2 / B3.3 / B3.4 / C1.8) and the Cortex-M4 Devices
 * Generic User Guide (DUI 0553A, 4.2 / 4.4 / 4.6).
 */
#ifndef TWIP_STM32F405_H
#define TWIP_STM32F405_H
#include <stdint.h>

#define TWIP_REG(addr) (*(volatile uint32_t *)(uintptr_t)(addr))

/* ---- memory map (RM0090 table 1) ---------------------------------------- */
#define TIM2_BASE   0x40000000u
#define TIM3_BASE   0x40000400u
#define TIM4_BASE   0x40000800u
#define USART2_BASE 0x40004400u
#define USART3_BASE 0x40004800u
#define I2C1_BASE   0x40005400u
#define ADC1_BASE   0x40012000u
#define GPIOA_BASE  0x40020000u
#define GPIOB_BASE  0x40020400u
#define GPIOC_BASE  0x40020800u
#define RCC_BASE    0x40023800u
#define FLASH_BASE_R 0x40023C00u

/* ---- RCC (RM0090 7.3) ---------------------------------------------------- */
#define RCC_CR       TWIP_REG(RCC_BASE + 0x00u)
#define RCC_PLLCFGR  TWIP_REG(RCC_BASE + 0x04u)
#define RCC_CFGR     TWIP_REG(RCC_BASE + 0x08u)
#define RCC_AHB1ENR  TWIP_REG(RCC_BASE + 0x30u)
#define RCC_APB1ENR  TWIP_REG(RCC_BASE + 0x40u)
#define RCC_APB2ENR  TWIP_REG(RCC_BASE + 0x44u)
#define RCC_CR_HSEON  (1u << 16)
#define RCC_CR_HSERDY (1u << 17)
#define RCC_CR_PLLON  (1u << 24)
#define RCC_CR_PLLRDY (1u << 25)
#define RCC_CFGR_SW_PLL   2u
#define RCC_CFGR_SWS_MASK (3u << 2)
#define RCC_CFGR_SWS_PLL  (2u << 2)
#define RCC_AHB1ENR_GPIOAEN (1u << 0)
#define RCC_AHB1ENR_GPIOBEN (1u << 1)
#define RCC_AHB1ENR_GPIOCEN (1u << 2)
#define RCC_APB1ENR_TIM2EN   (1u << 0)
#define RCC_APB1ENR_TIM3EN   (1u << 1)
#define RCC_APB1ENR_TIM4EN   (1u << 2)
#define RCC_APB1ENR_USART2EN (1u << 17)
#define RCC_APB1ENR_USART3EN (1u << 18)
#define RCC_APB1ENR_I2C1EN   (1u << 21)
#define RCC_APB2ENR_ADC1EN   (1u << 8)

/* ---- ADC1 (RM0090 13.13): one regular channel, software start -------------- */
#define ADC_SR(b)    TWIP_REG((b) + 0x00u)
#define ADC_CR2(b)   TWIP_REG((b) + 0x08u)
#define ADC_SMPR2(b) TWIP_REG((b) + 0x10u)
#define ADC_SQR1(b)  TWIP_REG((b) + 0x2Cu)
#define ADC_SQR3(b)  TWIP_REG((b) + 0x34u)
#define ADC_DR(b)    TWIP_REG((b) + 0x4Cu)
#define ADC_SR_EOC      (1u << 1)
#define ADC_CR2_ADON    (1u << 0)
#define ADC_CR2_SWSTART (1u << 30)

/* ---- FLASH interface (RM0090 3.9.1) -------------------------------------- */
#define FLASH_ACR TWIP_REG(FLASH_BASE_R + 0x00u)
#define FLASH_ACR_LATENCY_5WS 5u
#define FLASH_ACR_PRFTEN (1u << 8)
#define FLASH_ACR_ICEN   (1u << 9)
#define FLASH_ACR_DCEN   (1u << 10)

/* ---- GPIO (RM0090 8.4) --------------------------------------------------- */
#define GPIO_MODER(b)   TWIP_REG((b) + 0x00u)
#define GPIO_OTYPER(b)  TWIP_REG((b) + 0x04u)
#define GPIO_OSPEEDR(b) TWIP_REG((b) + 0x08u)
#define GPIO_PUPDR(b)   TWIP_REG((b) + 0x0Cu)
#define GPIO_IDR(b)     TWIP_REG((b) + 0x10u)
#define GPIO_BSRR(b)    TWIP_REG((b) + 0x18u)
#define GPIO_AFRL(b)    TWIP_REG((b) + 0x20u)
#define GPIO_AFRH(b)    TWIP_REG((b) + 0x24u)
#define GPIO_MODE_OUT 1u
#define GPIO_MODE_AF  2u

/* ---- general-purpose timers TIM2..TIM5 (RM0090 18.4) --------------------- */
#define TIM_CR1(b)   TWIP_REG((b) + 0x00u)
#define TIM_SMCR(b)  TWIP_REG((b) + 0x08u)
#define TIM_EGR(b)   TWIP_REG((b) + 0x14u)
#define TIM_CCMR1(b) TWIP_REG((b) + 0x18u)
#define TIM_CCER(b)  TWIP_REG((b) + 0x20u)
#define TIM_CNT(b)   TWIP_REG((b) + 0x24u)
#define TIM_PSC(b)   TWIP_REG((b) + 0x28u)
#define TIM_ARR(b)   TWIP_REG((b) + 0x2Cu)
#define TIM_CCR1(b)  TWIP_REG((b) + 0x34u)
#define TIM_CCR2(b)  TWIP_REG((b) + 0x38u)
#define TIM_CR1_CEN  (1u << 0)
#define TIM_CR1_ARPE (1u << 7)
#define TIM_SMCR_SMS_ENC3 3u            /* encoder mode 3: count on TI1 and TI2 edges */
#define TIM_CCMR1_CC1S_TI1 (1u << 0)
#define TIM_CCMR1_CC2S_TI2 (1u << 8)
#define TIM_CCMR1_OC1M_PWM1 (6u << 4)
#define TIM_CCMR1_OC1PE (1u << 3)
#define TIM_CCMR1_OC2M_PWM1 (6u << 12)
#define TIM_CCMR1_OC2PE (1u << 11)
#define TIM_CCER_CC1E (1u << 0)
#define TIM_CCER_CC2E (1u << 4)
#define TIM_EGR_UG (1u << 0)

/* ---- I2C (RM0090 27.6) --------------------------------------------------- */
#define I2C_CR1(b)   TWIP_REG((b) + 0x00u)
#define I2C_CR2(b)   TWIP_REG((b) + 0x04u)
#define I2C_DR(b)    TWIP_REG((b) + 0x10u)
#define I2C_SR1(b)   TWIP_REG((b) + 0x14u)
#define I2C_SR2(b)   TWIP_REG((b) + 0x18u)
#define I2C_CCR(b)   TWIP_REG((b) + 0x1Cu)
#define I2C_TRISE(b) TWIP_REG((b) + 0x20u)
#define I2C_CR1_PE    (1u << 0)
#define I2C_CR1_START (1u << 8)
#define I2C_CR1_STOP  (1u << 9)
#define I2C_CR1_ACK   (1u << 10)
#define I2C_CR1_SWRST (1u << 15)
#define I2C_SR1_SB    (1u << 0)
#define I2C_SR1_ADDR  (1u << 1)
#define I2C_SR1_BTF   (1u << 2)
#define I2C_SR1_RXNE  (1u << 6)
#define I2C_SR1_TXE   (1u << 7)
#define I2C_SR1_BERR  (1u << 8)
#define I2C_SR1_ARLO  (1u << 9)
#define I2C_SR1_AF    (1u << 10)
#define I2C_CCR_FS    (1u << 15)

/* ---- USART (RM0090 30.6) ------------------------------------------------- */
#define USART_SR(b)  TWIP_REG((b) + 0x00u)
#define USART_DR(b)  TWIP_REG((b) + 0x04u)
#define USART_BRR(b) TWIP_REG((b) + 0x08u)
#define USART_CR1(b) TWIP_REG((b) + 0x0Cu)
#define USART_SR_ORE  (1u << 3)
#define USART_SR_RXNE (1u << 5)
#define USART_SR_TXE  (1u << 7)
#define USART_CR1_RE     (1u << 2)
#define USART_CR1_TE     (1u << 3)
#define USART_CR1_RXNEIE (1u << 5)
#define USART_CR1_TXEIE  (1u << 7)
#define USART_CR1_UE     (1u << 13)

/* ---- Cortex-M4 core (ARMv7-M ARM B3.2-B3.4, C1.8) ------------------------ */
#define SYST_CSR   TWIP_REG(0xE000E010u)
#define SYST_RVR   TWIP_REG(0xE000E014u)
#define SYST_CVR   TWIP_REG(0xE000E018u)
#define SYST_CSR_ENABLE    (1u << 0)
#define SYST_CSR_TICKINT   (1u << 1)
#define SYST_CSR_CLKSOURCE (1u << 2)   /* 1: processor clock */
#define NVIC_ISER(n) TWIP_REG(0xE000E100u + 4u * (n))
#define NVIC_IPR_BYTE(irq) (*(volatile uint8_t *)(uintptr_t)(0xE000E400u + (irq)))
#define SCB_SHPR3  TWIP_REG(0xE000ED20u)  /* byte 3: SysTick priority */
#define SCB_CPACR  TWIP_REG(0xE000ED88u)
#define SCB_CPACR_CP10_CP11_FULL (0xFu << 20)
#define DEMCR      TWIP_REG(0xE000EDFCu)
#define DEMCR_TRCENA (1u << 24)
#define DWT_CTRL   TWIP_REG(0xE0001000u)
#define DWT_CYCCNT TWIP_REG(0xE0001004u)
#define DWT_CTRL_CYCCNTENA (1u << 0)

/* IRQ numbers (RM0090 table 61) */
#define IRQ_USART2 38u
#define IRQ_USART3 39u
#define N_IRQ 82u

#endif /* TWIP_STM32F405_H */
