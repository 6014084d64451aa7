# Repository-level CMake project of the cross build (cmake --preset cortex-m4f,
# see CMakePresets.json and docs/target.md). The host/Python build does not use
# this file: setup.py builds firmware/CMakeLists.txt directly.
cmake_minimum_required(VERSION 3.21)
project(twip_target C)

if(NOT CMAKE_CROSSCOMPILING)
  message(FATAL_ERROR "This project is the Cortex-M4F target build: use `cmake --preset cortex-m4f` "
                      "(the host library is firmware/CMakeLists.txt)")
endif()

# mavgen (TWIP_LINK) runs under the Python that has pymavlink: the active
# virtual environment first, then the PATH's python3.
set(Python3_FIND_VIRTUALENV FIRST)
set(Python3_FIND_STRATEGY LOCATION)

# Call graph with per-function stack use (one .ci file per object) for the
# worst-case stack depth of tools/target/report.py.
add_compile_options(-fcallgraph-info=su)

# The image leaves the parameter descriptions out of flash (about 5.5 kB):
# nothing on the target reads them; the host/Python build keeps them.
set(TWIP_PARAM_DOCS OFF CACHE BOOL "Keep the parameter descriptions in the parameter table")

# The image always has the command link (pymavlink at build time: mavgen);
# firmware/CMakeLists.txt's TWIP_LINK=ON refuses to configure without it.
set(TWIP_LINK ON CACHE STRING "MAVLink command link: AUTO, ON (needs Python 3 with pymavlink) or OFF")

add_subdirectory(firmware)
add_subdirectory(firmware/target)

find_package(Python3 REQUIRED COMPONENTS Interpreter)
set(TWIP_BUDGETS "" CACHE STRING "budget overrides for report.py, e.g. flash=65536;ram=16384")
set(TWIP_REPORT_ARGS "" CACHE STRING "extra arguments of tools/target/report.py (e.g. --no-callgrind)")
# The report: every figure next to its budget; non-zero exit (a failed
# build) when a check fails. ALL, so `cmake --build --preset cortex-m4f` prints it.
add_custom_target(twip_target_report ALL
  COMMAND ${Python3_EXECUTABLE} ${CMAKE_SOURCE_DIR}/tools/target/report.py
          --build-dir ${CMAKE_BINARY_DIR}
          --elf $<TARGET_FILE:firmware.elf>
          --map ${CMAKE_BINARY_DIR}/firmware/target/firmware.map
          --objdump ${CMAKE_OBJDUMP} --nm ${CMAKE_NM} --cc ${CMAKE_C_COMPILER}
          --python ${Python3_EXECUTABLE}
          ${TWIP_REPORT_ARGS}
  DEPENDS firmware.elf
  WORKING_DIRECTORY ${CMAKE_SOURCE_DIR}
  USES_TERMINAL
  VERBATIM)
if(TARGET firmware_qemu.elf)
  add_dependencies(twip_target_report firmware_qemu.elf)
endif()
