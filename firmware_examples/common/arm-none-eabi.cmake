# Shared part of the Cortex-M toolchain files: arm-none-eabi-gcc + newlib with semihosting
# (rdimon). Each target's toolchain.cmake sets TENET_CPU_FLAGS and then includes this file.
set(CMAKE_SYSTEM_NAME Generic)
set(CMAKE_SYSTEM_PROCESSOR arm)
set(CMAKE_C_COMPILER arm-none-eabi-gcc)
set(CMAKE_ASM_COMPILER arm-none-eabi-gcc)
set(CMAKE_TRY_COMPILE_TARGET_TYPE STATIC_LIBRARY) # no startup code exists at try-compile time

# -ffp-contract=off: no fused multiply-add, so float results equal the host build bit for bit.
set(CMAKE_C_FLAGS_INIT "${TENET_CPU_FLAGS} -mthumb -ffp-contract=off -ffunction-sections -fdata-sections")
set(CMAKE_ASM_FLAGS_INIT "${TENET_CPU_FLAGS} -mthumb")
# rdimon: newlib's semihosting syscalls (printf and exit go through the debugger interface that
# QEMU implements); -nostartfiles: our own Reset_Handler replaces newlib's crt0.
set(CMAKE_EXE_LINKER_FLAGS_INIT "--specs=rdimon.specs -nostartfiles -Wl,--gc-sections")

set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
