# Cortex-M3, no FPU: float32 runs in libgcc's soft-float routines (QEMU lm3s6965evb).
set(TENET_CPU_FLAGS "-mcpu=cortex-m3 -mfloat-abi=soft")
include(${CMAKE_CURRENT_LIST_DIR}/../common/arm-none-eabi.cmake)
