cmake_minimum_required(VERSION 3.16)
project(twip_firmware VERSION 0.1.0 LANGUAGES C)
include(GNUInstallDirs)

# The one source list of the firmware. The Python build (setup.py) builds this
# same CMake project and links the cffi extension against the library it makes.
set(TWIP_SOURCES
  src/common.c
  src/params.c
  src/imu.c
  src/attitude.c
  src/odometry.c
  src/uwb.c
  src/estimator.c
  src/trajectory.c
  src/control.c
  src/supervisor.c
  src/traction.c
  src/recovery.c
  src/tick.c
  src/motor.c
  src/twip.c
  src/link.c
  src/board.c
)

option(TWIP_WERROR "Treat warnings as errors" ON)
# The MAVLink command link needs pymavlink at build time (its mavgen generates
# the C headers from mavlink/twip.xml; nothing generated is committed).
#   ON   the link is built; configuring fails when pymavlink is missing
#   OFF  no link: twip_step() skips the link section, twip_link_rx() takes no
#        byte, nothing is ever sent, twip_link_set_key() returns
#        TWIP_ERR_UNAVAILABLE and twip_link_stats_t.enabled is 0 (docs/link.md)
#   AUTO ON when the Python 3 CMake finds has pymavlink, else OFF (one line says so)
# The Python build (setup.py) and the cross build (CMakePresets.json) set ON.
set(TWIP_LINK AUTO CACHE STRING "MAVLink command link: AUTO, ON (needs Python 3 with pymavlink) or OFF")
set_property(CACHE TWIP_LINK PROPERTY STRINGS AUTO ON OFF)

# The parameter table's one-line descriptions (twip_param_desc_t.desc, about
# 5.5 kB of strings) are read only by the host (pytwip's param_table); no link
# message carries them. OFF leaves them out (desc is "" for every entry): the
# Cortex-M4F image's default (../CMakeLists.txt, docs/target.md).
option(TWIP_PARAM_DOCS "Keep the parameter descriptions in the parameter table" ON)

# libFuzzer harness of the link RX path (fuzz/fuzz_link.c, docs/security.md):
# configure with CC=clang -DTWIP_FUZZ=ON; the library is then built with
# ASan + UBSan and libFuzzer's coverage instrumentation.
option(TWIP_FUZZ "Build the libFuzzer link harness (clang, ASan+UBSan)" OFF)
if(TWIP_FUZZ)
  if(NOT CMAKE_C_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "TWIP_FUZZ=ON needs clang (CC=clang)")
  endif()
  # Sanitizers and coverage on the input path (link, parameter table, mode
  # machine); the sensing/control modules stay plain -O2 so a tick is cheap
  # (ASan works with uninstrumented code, and the sensor inputs are fixed).
  set(TWIP_SAN -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer -g)
  set_source_files_properties(src/link.c src/twip.c src/supervisor.c src/params.c src/common.c
    PROPERTIES COMPILE_OPTIONS "${TWIP_SAN};-fsanitize=fuzzer-no-link")
  add_link_options(${TWIP_SAN})
endif()

add_library(twip STATIC ${TWIP_SOURCES})
add_library(twip::twip ALIAS twip) # the installed package's name, also for add_subdirectory users
target_include_directories(twip PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
set_target_properties(twip PROPERTIES C_STANDARD 11 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
# The strict warning set, shared with the target image (firmware/target/).
set(TWIP_WARNING_FLAGS
  -Wall -Wextra -Wdouble-promotion -Wconversion -Wfloat-conversion -Wshadow
  -Wstrict-prototypes -Wmissing-prototypes -Wundef -Wvla -fno-common)
get_directory_property(TWIP_HAS_PARENT PARENT_DIRECTORY)
if(TWIP_HAS_PARENT)
  set(TWIP_WARNING_FLAGS ${TWIP_WARNING_FLAGS} PARENT_SCOPE)
endif()
target_compile_options(twip PRIVATE ${TWIP_WARNING_FLAGS})
# No floating-point contraction (a*b + c fused into one FMA, rounded once): the
# firmware's float32 results are then those of the C source on every compiler
# and host, as the golden trace (tests/golden/, docs/firmware.md "The golden
# trace") and the simulator's C (setup.py) assume. GCC in ISO C mode (-std=c11)
# already does not contract, clang does by default (e.g. on arm64 hosts);
# GCC 12 makes the same code with and without it, host and Cortex-M4F.
target_compile_options(twip PRIVATE -ffp-contract=off)
if(NOT TWIP_PARAM_DOCS)
  set_property(SOURCE src/twip.c src/supervisor.c APPEND PROPERTY COMPILE_DEFINITIONS TWIP_PARAM_DOCS=0)
endif()
if(TWIP_WERROR)
  target_compile_options(twip PRIVATE -Werror)
endif()
if(NOT CMAKE_CROSSCOMPILING)
  target_link_libraries(twip PUBLIC m)
endif()

# Host-only: the per-tick instruction-count driver of tools/target/report.py
# (tools/target/tickbench.c, run under valgrind's callgrind).
option(TWIP_TICKBENCH "Build the host tick benchmark driver (tools/target/tickbench.c)" OFF)
# link.c views an opaque byte block of twip_link_t as the MAVLink state structs
set_property(SOURCE src/link.c APPEND PROPERTY COMPILE_OPTIONS "-fno-strict-aliasing")

# Resolve TWIP_LINK into TWIP_LINK_ENABLED (what the rest of the build tests).
string(TOUPPER "${TWIP_LINK}" TWIP_LINK_MODE)
if(TWIP_LINK_MODE MATCHES "^(ON|YES|TRUE|Y|1)$")
  set(TWIP_LINK_MODE ON)
elseif(TWIP_LINK_MODE MATCHES "^(OFF|NO|FALSE|N|0)$")
  set(TWIP_LINK_MODE OFF)
elseif(NOT TWIP_LINK_MODE STREQUAL "AUTO")
  message(FATAL_ERROR "TWIP_LINK must be AUTO, ON or OFF (got '${TWIP_LINK}')")
endif()
set(TWIP_LINK_ENABLED OFF)
if(NOT TWIP_LINK_MODE STREQUAL "OFF")
  # the Python of an active virtual environment first, then the PATH's
  set(Python3_FIND_VIRTUALENV FIRST)
  set(Python3_FIND_STRATEGY LOCATION)
  if(TWIP_LINK_MODE STREQUAL "ON")
    find_package(Python3 REQUIRED COMPONENTS Interpreter)
  else()
    find_package(Python3 QUIET COMPONENTS Interpreter)
  endif()
  set(TWIP_PYMAVLINK_RC 1)
  if(Python3_Interpreter_FOUND)
    execute_process(
      COMMAND ${Python3_EXECUTABLE} -c "import os, pymavlink; print(os.path.join(os.path.dirname(pymavlink.__file__), 'dialects', 'v20'))"
      OUTPUT_VARIABLE TWIP_PYMAVLINK_XML_DIR OUTPUT_STRIP_TRAILING_WHITESPACE
      RESULT_VARIABLE TWIP_PYMAVLINK_RC ERROR_QUIET)
  endif()
  if(TWIP_PYMAVLINK_RC EQUAL 0 AND EXISTS "${TWIP_PYMAVLINK_XML_DIR}/common.xml")
    set(TWIP_LINK_ENABLED ON)
  elseif(TWIP_LINK_MODE STREQUAL "ON")
    message(FATAL_ERROR "TWIP_LINK=ON needs pymavlink for ${Python3_EXECUTABLE} "
                        "(${Python3_EXECUTABLE} -m pip install pymavlink), or configure with -DTWIP_LINK=OFF")
  else()
    if(Python3_Interpreter_FOUND)
      set(TWIP_LINK_WHY "pymavlink is not installed for ${Python3_EXECUTABLE}")
    else()
      set(TWIP_LINK_WHY "no Python 3 interpreter found")
    endif()
    message(STATUS "twip: building WITHOUT the MAVLink command link (TWIP_LINK=AUTO: ${TWIP_LINK_WHY}); "
                   "to build it: pip install pymavlink (or -DPython3_EXECUTABLE=a Python that has it) and -DTWIP_LINK=ON")
  endif()
endif()
if(TWIP_LINK_ENABLED)
  message(STATUS "twip: MAVLink command link ON (mavgen of ${Python3_EXECUTABLE})")
elseif(TWIP_LINK_MODE STREQUAL "OFF")
  message(STATUS "twip: building WITHOUT the MAVLink command link (TWIP_LINK=OFF)")
endif()
if(TWIP_HAS_PARENT)
  set(TWIP_LINK_ENABLED ${TWIP_LINK_ENABLED} PARENT_SCOPE) # firmware/target's QEMU bench image
endif()

if(TWIP_LINK_ENABLED)
  # MAVLink C headers generated at build time from our dialect (nothing
  # generated is committed). mavgen resolves <include>common.xml</include>
  # beside the dialect file, so pymavlink's common/standard/minimal XML are
  # copied next to a copy of ours in the build tree.
  set(TWIP_MAV_XML_DIR ${CMAKE_CURRENT_BINARY_DIR}/mavlink_xml)
  set(TWIP_MAV_GEN_DIR ${CMAKE_CURRENT_BINARY_DIR}/generated)
  set(TWIP_MAV_STAMP ${TWIP_MAV_GEN_DIR}/mavlink/twip/mavlink.h)
  if(TWIP_HAS_PARENT)
    set(TWIP_MAV_GEN_DIR ${TWIP_MAV_GEN_DIR} PARENT_SCOPE) # firmware/target's QEMU bench image
  endif()
  add_custom_command(
    OUTPUT ${TWIP_MAV_STAMP}
    COMMAND ${CMAKE_COMMAND} -E remove_directory ${TWIP_MAV_GEN_DIR}/mavlink
    COMMAND ${CMAKE_COMMAND} -E make_directory ${TWIP_MAV_XML_DIR}
    COMMAND ${CMAKE_COMMAND} -E copy
            ${TWIP_PYMAVLINK_XML_DIR}/common.xml ${TWIP_PYMAVLINK_XML_DIR}/standard.xml
            ${TWIP_PYMAVLINK_XML_DIR}/minimal.xml ${CMAKE_CURRENT_SOURCE_DIR}/mavlink/twip.xml
            ${TWIP_MAV_XML_DIR}/
    COMMAND ${Python3_EXECUTABLE} -m pymavlink.tools.mavgen --lang=C --wire-protocol=2.0
            -o ${TWIP_MAV_GEN_DIR}/mavlink ${TWIP_MAV_XML_DIR}/twip.xml
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/mavlink/twip.xml
    COMMENT "mavgen: MAVLink 2 C headers from mavlink/twip.xml"
    VERBATIM)
  add_custom_target(twip_mavlink_headers DEPENDS ${TWIP_MAV_STAMP})
  add_dependencies(twip twip_mavlink_headers)
  # SYSTEM: the generated code is not -Wconversion clean; ours keeps every warning
  target_include_directories(twip SYSTEM PRIVATE ${TWIP_MAV_GEN_DIR})
  target_compile_definitions(twip PRIVATE TWIP_HAVE_MAVLINK=1)
  # link.c must be recompiled when the headers are regenerated
  set_property(SOURCE src/link.c APPEND PROPERTY OBJECT_DEPENDS ${TWIP_MAV_STAMP})
endif()

if(TWIP_TICKBENCH AND TWIP_LINK_ENABLED AND NOT CMAKE_CROSSCOMPILING)
  add_executable(twip_tickbench ${CMAKE_CURRENT_SOURCE_DIR}/../tools/target/tickbench.c)
  target_link_libraries(twip_tickbench PRIVATE twip)
  set_target_properties(twip_tickbench PROPERTIES C_STANDARD 11 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
  # the driver packs its MAVLink frames with the generated headers
  add_dependencies(twip_tickbench twip_mavlink_headers)
  target_include_directories(twip_tickbench SYSTEM PRIVATE ${TWIP_MAV_GEN_DIR})
  target_compile_definitions(twip_tickbench PRIVATE TWIP_HAVE_MAVLINK=1)
endif()

if(TWIP_FUZZ)
  if(NOT TWIP_LINK_ENABLED)
    message(FATAL_ERROR "TWIP_FUZZ=ON needs the link (pymavlink; -DTWIP_LINK=ON)")
  endif()
  add_executable(twip_fuzz_link ${CMAKE_CURRENT_SOURCE_DIR}/../fuzz/fuzz_link.c)
  target_link_libraries(twip_fuzz_link PRIVATE twip)
  set_target_properties(twip_fuzz_link PROPERTIES C_STANDARD 11 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
  target_compile_options(twip_fuzz_link PRIVATE -fsanitize=fuzzer -Wall -Wextra -Werror)
  target_link_options(twip_fuzz_link PRIVATE -fsanitize=fuzzer)
endif()

# ---- install: the static library, the public headers and a CMake package ----
# cmake --install BUILD --prefix P, then in a consumer project
#   find_package(twip CONFIG REQUIRED)   # CMAKE_PREFIX_PATH=P
#   target_link_libraries(app PRIVATE twip::twip)
# The public headers do not include the generated MAVLink headers, so those
# are not installed. twip_LINK (ON/OFF) in the package says which library it is.
include(CMakePackageConfigHelpers)
set(TWIP_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/twip)
install(TARGETS twip EXPORT twipTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(DIRECTORY include/twip DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} FILES_MATCHING PATTERN "*.h")
install(EXPORT twipTargets NAMESPACE twip:: DESTINATION ${TWIP_CMAKE_DIR} FILE twipTargets.cmake)
configure_package_config_file(${CMAKE_CURRENT_SOURCE_DIR}/cmake/twipConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/twipConfig.cmake INSTALL_DESTINATION ${TWIP_CMAKE_DIR})
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/twipConfigVersion.cmake
  VERSION ${PROJECT_VERSION} COMPATIBILITY SameMajorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/twipConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/twipConfigVersion.cmake
  DESTINATION ${TWIP_CMAKE_DIR})

# ---- C unit tests (cmocka, CTest): tests/c/ --------------------------------
# Default ON for a top-level host build when cmocka is found
# (apt-get install libcmocka-dev); OFF for the cross build, the fuzz build
# and when cmocka is missing. ON without cmocka is an error.
set(TWIP_TESTS_DIR ${CMAKE_CURRENT_SOURCE_DIR}/../tests/c)
set(TWIP_CMOCKA_FOUND OFF)
if(NOT CMAKE_CROSSCOMPILING AND EXISTS ${TWIP_TESTS_DIR}/CMakeLists.txt)
  include(${TWIP_TESTS_DIR}/cmocka.cmake)
endif()
if(TWIP_CMOCKA_FOUND AND NOT TWIP_HAS_PARENT AND NOT TWIP_FUZZ)
  set(TWIP_TESTS_DEFAULT ON)
else()
  set(TWIP_TESTS_DEFAULT OFF)
endif()
option(TWIP_TESTS "Build the C unit tests (cmocka) and register them with CTest" ${TWIP_TESTS_DEFAULT})
if(TWIP_TESTS)
  if(CMAKE_CROSSCOMPILING)
    message(FATAL_ERROR "TWIP_TESTS=ON is for host builds (the tests run on the build machine)")
  endif()
  if(NOT EXISTS ${TWIP_TESTS_DIR}/CMakeLists.txt)
    message(FATAL_ERROR "TWIP_TESTS=ON: the C tests (tests/c/) are not in this source tree")
  endif()
  if(NOT TWIP_CMOCKA_FOUND)
    message(FATAL_ERROR "TWIP_TESTS=ON needs cmocka (apt-get install libcmocka-dev), or -DTWIP_TESTS=OFF")
  endif()
  enable_testing()
  add_subdirectory(${TWIP_TESTS_DIR} ${CMAKE_CURRENT_BINARY_DIR}/tests)
elseif(NOT TWIP_HAS_PARENT AND NOT CMAKE_CROSSCOMPILING AND NOT TWIP_FUZZ)
  message(STATUS "twip: C unit tests off (TWIP_TESTS=OFF${TWIP_CMOCKA_WHY})")
endif()
