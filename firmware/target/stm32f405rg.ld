/* Linker script of the twip target image: STM32F405RG.
 *
 * The part has 1 MiB of flash at 0x08000000 and 192 KiB of RAM: 112 KiB SRAM1
 * at 0x20000000 and 16 KiB SRAM2 at 0x2001C000 (contiguous: the 128 KiB "main
 * SRAM"), and 64 KiB of core-coupled memory (CCM) at 0x10000000 (RM0090
 * section 2.3, table 1, and 2.3.1). This script uses the 128 KiB main SRAM
 * only, for .data, .bss and the stack; CCM is left unused (free for a later
 * move of the stack or the firmware object, which never see DMA).
 *
 * No heap: there is no .heap section, no `end`/`_end` symbol for an _sbrk, and
 * no _sbrk is linked (tools/target/check.py fails the build if malloc, free,
 * _sbrk or _malloc_r appear in the image).
 */
ENTRY(Reset_Handler)

MEMORY
{
  FLASH (rx)  : ORIGIN = 0x08000000, LENGTH = 1024K
  RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 128K
  CCMRAM (rw) : ORIGIN = 0x10000000, LENGTH = 64K
}

/* Reserved main stack (the tick runs in the SysTick handler on it). */
_stack_size = 8K;

SECTIONS
{
  .isr_vector ORIGIN(FLASH) :
  {
    KEEP(*(.isr_vector))
  } > FLASH

  .text :
  {
    . = ALIGN(4);
    *(.text .text.*)
    *(.rodata .rodata.*)
    *(.glue_7) *(.glue_7t) *(.vfp11_veneer) *(.v4_bx)
    . = ALIGN(4);
  } > FLASH

  .ARM.extab : { *(.ARM.extab* .gnu.linkonce.armextab.*) } > FLASH
  .ARM.exidx :
  {
    __exidx_start = .;
    *(.ARM.exidx* .gnu.linkonce.armexidx.*)
    __exidx_end = .;
  } > FLASH

  _sidata = LOADADDR(.data);
  .data :
  {
    . = ALIGN(4);
    _sdata = .;
    *(.data .data.*)
    . = ALIGN(4);
    _edata = .;
  } > RAM AT > FLASH

  .bss (NOLOAD) :
  {
    . = ALIGN(4);
    _sbss = .;
    *(.bss .bss.*)
    *(COMMON)
    . = ALIGN(4);
    _ebss = .;
  } > RAM

  .stack (NOLOAD) :
  {
    . = ALIGN(8);
    _sstack = .;
    . = . + _stack_size;
    . = ALIGN(8);
    _estack = .;
  } > RAM

  /DISCARD/ : { *(.init) *(.fini) *(.init_array*) *(.fini_array*) *(.preinit_array*) }

  .ARM.attributes 0 : { *(.ARM.attributes) }
}
