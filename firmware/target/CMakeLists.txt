# The bare-metal STM32F405RG image (cross builds only, via the cortex-m4f
# presets of the repository's CMakePresets.json). The firmware library is the
# one source list of ../CMakeLists.txt; this adds the startup code, the board
# layer and main.
set(TWIP_TARGET_LD ${CMAKE_CURRENT_SOURCE_DIR}/stm32f405rg.ld)
add_executable(firmware.elf main.c board_stm32.c startup.c)
target_link_libraries(firmware.elf PRIVATE twip)
target_include_directories(firmware.elf PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
set_target_properties(firmware.elf PROPERTIES C_STANDARD 11 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF
                      LINK_DEPENDS ${TWIP_TARGET_LD})
target_compile_options(firmware.elf PRIVATE ${TWIP_WARNING_FLAGS})
if(TWIP_WERROR)
  target_compile_options(firmware.elf PRIVATE -Werror)
endif()
# -nostartfiles: our startup.c is the only start-up code; no _sbrk is provided,
# so anything pulling malloc fails to link (and check.py looks for it anyway).
target_link_options(firmware.elf PRIVATE -nostartfiles -T${TWIP_TARGET_LD}
                    -Wl,-Map=${CMAKE_CURRENT_BINARY_DIR}/firmware.map -Wl,--print-memory-usage
                    -Wl,--no-warn-rwx-segments)
target_link_libraries(firmware.elf PRIVATE m)
add_custom_command(TARGET firmware.elf POST_BUILD
  COMMAND ${CMAKE_OBJCOPY} -O binary $<TARGET_FILE:firmware.elf> ${CMAKE_CURRENT_BINARY_DIR}/firmware.bin
  COMMAND ${CMAKE_OBJCOPY} -O ihex $<TARGET_FILE:firmware.elf> ${CMAKE_CURRENT_BINARY_DIR}/firmware.hex
  COMMENT "firmware.bin, firmware.hex"
  VERBATIM)
