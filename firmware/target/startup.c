/**
 * @file startup.c
 * @brief Reset handler and vector table of the STM32F405 target image.
 *
 * The reset handler runs before any C object is valid: it enables the FPU
 * (CPACR CP10/CP11 full access, then DSB/ISB, ARMv7-M ARM B3.2.20) before any
 * float instruction can execute, copies .data from flash, zeroes .bss and calls
 * main(). No C library start-up is linked (-nostartfiles): there are no static
 * constructors and there is no heap (no _sbrk), so malloc cannot link.
 * Handler names are the CMSIS ones (the only unprefixed symbols of the image).
 */
#include <stdint.h>
#include "stm32f405.h"
#include "target.h"

/* Linker script symbols (stm32f405rg.ld). */
extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;

int main(void);

void Reset_Handler(void)
{
  SCB_CPACR |= SCB_CPACR_CP10_CP11_FULL;
  __asm__ volatile("dsb\n\tisb" ::: "memory");
  const uint32_t *src = &_sidata;
  for (uint32_t *dst = &_sdata; dst < &_edata;) {
    *dst++ = *src++;
  }
  for (uint32_t *dst = &_sbss; dst < &_ebss;) {
    *dst++ = 0u;
  }
  (void)main();
  for (;;) {
    __asm__ volatile("wfi");
  }
}

/* Any unexpected exception or interrupt: stop here (a debugger sees the
 * active vector in IPSR); the watchdog of a real board would reset. */
void Default_Handler(void)
{
  for (;;) {
  }
}

void NMI_Handler(void) __attribute__((weak, alias("Default_Handler")));
void HardFault_Handler(void) __attribute__((weak, alias("Default_Handler")));
void MemManage_Handler(void) __attribute__((weak, alias("Default_Handler")));
void BusFault_Handler(void) __attribute__((weak, alias("Default_Handler")));
void UsageFault_Handler(void) __attribute__((weak, alias("Default_Handler")));
void SVC_Handler(void) __attribute__((weak, alias("Default_Handler")));
void DebugMon_Handler(void) __attribute__((weak, alias("Default_Handler")));
void PendSV_Handler(void) __attribute__((weak, alias("Default_Handler")));
/* Strong definitions in main.c / board_stm32.c; weak here so the QEMU bench
 * image (tools/target/tickbench.c) links without the board layer.
 * report.py checks that firmware.elf's SysTick_Handler is not Default_Handler. */
void SysTick_Handler(void) __attribute__((weak, alias("Default_Handler")));
void USART2_IRQHandler(void) __attribute__((weak, alias("Default_Handler")));
void USART3_IRQHandler(void) __attribute__((weak, alias("Default_Handler")));

typedef void (*twip_vector_t)(void);

/* 16 core exception entries + 82 STM32F405 interrupts (RM0090 table 61). The
 * first word is the initial stack pointer. Kept by KEEP() in the linker script. */
__attribute__((section(".isr_vector"), used))
const twip_vector_t twip_vector_table[16u + N_IRQ] = {
  [0] = (twip_vector_t)(uintptr_t)&_estack,
  [1] = Reset_Handler,
  [2] = NMI_Handler,
  [3] = HardFault_Handler,
  [4] = MemManage_Handler,
  [5] = BusFault_Handler,
  [6] = UsageFault_Handler,
  [11] = SVC_Handler,
  [12] = DebugMon_Handler,
  [14] = PendSV_Handler,
  [15] = SysTick_Handler,
  [16u + IRQ_USART2] = USART2_IRQHandler,
  [16u + IRQ_USART3] = USART3_IRQHandler,
};
