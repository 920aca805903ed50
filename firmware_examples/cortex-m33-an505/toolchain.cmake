# Cortex-M33 (Armv8-M Mainline) with single-precision FPU, hard-float ABI (QEMU mps2-an505).
set(TENET_CPU_FLAGS "-mcpu=cortex-m33 -mfpu=fpv5-sp-d16 -mfloat-abi=hard")
include(${CMAKE_CURRENT_LIST_DIR}/../common/arm-none-eabi.cmake)
