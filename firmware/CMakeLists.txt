cmake_minimum_required(VERSION 3.16)
project(twip_firmware C)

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
  src/twip.c
)

option(TWIP_WERROR "Treat warnings as errors" ON)

add_library(twip STATIC ${TWIP_SOURCES})
target_include_directories(twip PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
set_target_properties(twip PROPERTIES C_STANDARD 11 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
target_compile_options(twip PRIVATE
  -Wall -Wextra -Wdouble-promotion -Wconversion -Wfloat-conversion -Wshadow
  -Wstrict-prototypes -Wmissing-prototypes -Wundef -Wvla -fno-common)
if(TWIP_WERROR)
  target_compile_options(twip PRIVATE -Werror)
endif()
if(NOT CMAKE_CROSSCOMPILING)
  target_link_libraries(twip PUBLIC m)
endif()
