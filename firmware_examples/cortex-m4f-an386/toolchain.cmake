# Cortex-M4F with single-precision FPU, hard-float ABI (QEMU mps2-an386).
set(TENET_CPU_FLAGS "-mcpu=cortex-m4 -mfpu=fpv4-sp-d16 -mfloat-abi=hard")
include(${CMAKE_CURRENT_LIST_DIR}/../common/arm-none-eabi.cmake)
