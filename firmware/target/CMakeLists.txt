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

# The QEMU bench image (tools/target/qemu_tick.py runs it on qemu-system-arm
# -M netduinoplus2): the host tick driver's scenarios on the target CPU, the
# same startup code and linker script, semihosting output. QEMU 7.2's STM32F405
# has no I2C model, so this image feeds a fake MPU-6050 instead of the board
# layer. Not the firmware image: the checks of report.py do not apply to it.
add_executable(firmware_qemu.elf ${CMAKE_CURRENT_SOURCE_DIR}/../../tools/target/tickbench.c startup.c)
target_link_libraries(firmware_qemu.elf PRIVATE twip m)
target_include_directories(firmware_qemu.elf PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_definitions(firmware_qemu.elf PRIVATE TWIP_TICKBENCH_QEMU=1)
set_target_properties(firmware_qemu.elf PROPERTIES C_STANDARD 11 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF
                      LINK_DEPENDS ${TWIP_TARGET_LD})
if(TWIP_LINK_ENABLED)
  add_dependencies(firmware_qemu.elf twip_mavlink_headers)
  target_include_directories(firmware_qemu.elf SYSTEM PRIVATE ${TWIP_MAV_GEN_DIR})
  target_compile_definitions(firmware_qemu.elf PRIVATE TWIP_HAVE_MAVLINK=1)
  target_link_options(firmware_qemu.elf PRIVATE -nostartfiles -T${TWIP_TARGET_LD}
                      -Wl,-Map=${CMAKE_CURRENT_BINARY_DIR}/firmware_qemu.map -Wl,--no-warn-rwx-segments)
else()
  set_target_properties(firmware_qemu.elf PROPERTIES EXCLUDE_FROM_ALL ON)
endif()
