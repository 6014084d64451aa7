# Toolchain file: Debian's gcc-arm-none-eabi + libnewlib-arm-none-eabi, for a
# Cortex-M4F with the single-precision FPU used in hard-float ABI
#   apt-get install -y gcc-arm-none-eabi libnewlib-arm-none-eabi
# Used by the cortex-m4f presets (CMakePresets.json); see docs/target.md.
set(CMAKE_SYSTEM_NAME Generic)
set(CMAKE_SYSTEM_PROCESSOR arm)

set(TWIP_ARM_PREFIX arm-none-eabi- CACHE STRING "prefix of the cross tools")
find_program(CMAKE_C_COMPILER ${TWIP_ARM_PREFIX}gcc REQUIRED)
find_program(CMAKE_OBJCOPY ${TWIP_ARM_PREFIX}objcopy REQUIRED)
find_program(CMAKE_OBJDUMP ${TWIP_ARM_PREFIX}objdump REQUIRED)
find_program(CMAKE_NM ${TWIP_ARM_PREFIX}nm REQUIRED)
find_program(CMAKE_SIZE ${TWIP_ARM_PREFIX}size)
set(CMAKE_ASM_COMPILER ${CMAKE_C_COMPILER})

# No host executables can run: let try_compile build a static library.
set(CMAKE_TRY_COMPILE_TARGET_TYPE STATIC_LIBRARY)

set(TWIP_ARM_CPU_FLAGS "-mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard")
# Sections per function/object so --gc-sections can drop the unused ones;
# -fstack-usage writes a .su file per object (tools/target/report.py reads them).
set(CMAKE_C_FLAGS_INIT "${TWIP_ARM_CPU_FLAGS} -ffunction-sections -fdata-sections -fstack-usage")
set(CMAKE_EXE_LINKER_FLAGS_INIT "${TWIP_ARM_CPU_FLAGS} -Wl,--gc-sections")

# The two variants (build types): size-optimised and speed-optimised. Cache
# entries, not CMAKE_C_FLAGS_<CONFIG>_INIT: CMake appends its own GNU defaults
# to the _INIT values, so an _INIT of "-O2 -DNDEBUG" became
# "-O2 -DNDEBUG -O3 -DNDEBUG" (the last -O wins: the "-O2" variant was -O3).
set(CMAKE_C_FLAGS_MINSIZEREL "-Os -DNDEBUG" CACHE STRING "C flags of the -Os variant (MinSizeRel)")
# The -O2 variant inlines less than GCC 12's -O2 defaults (max-inline-insns-single
# 70 -> 10, max-inline-insns-auto 15 -> 10: what -finline-limit=20 sets). That
# keeps mavgen's static inline pack/finalize code out of most call sites
# (-888 B, mostly link.c) at about the same QEMU tick figures; every other -O2
# optimisation stays on. docs/target.md, "The -O2 variant", has the numbers.
set(CMAKE_C_FLAGS_RELEASE "-O2 -DNDEBUG --param=max-inline-insns-single=10 --param=max-inline-insns-auto=10"
    CACHE STRING "C flags of the -O2 variant (Release)")

set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
