# RV32IMAC (no FPU, the common microcontroller profile), ilp32 soft-float ABI, picolibc with
# semihosting (QEMU riscv32 virt, machine mode, -bios none). picolibc's crt0-semihost is the
# startup code: it sets sp/gp, points mtvec at a trap handler that prints the trap and exits
# through semihosting with status 1, copies .data, zeroes .bss, sets up TLS, calls main and exits
# with its return value. (Without --crt0=semihost main returns, output is never flushed and
# QEMU hangs.) Override the ISA with -DTENET_RISCV_ARCH=rv32imafc -DTENET_RISCV_ABI=ilp32f.
set(CMAKE_SYSTEM_NAME Generic)
set(CMAKE_SYSTEM_PROCESSOR riscv32)
set(CMAKE_C_COMPILER riscv64-unknown-elf-gcc)
set(CMAKE_ASM_COMPILER riscv64-unknown-elf-gcc)
set(CMAKE_TRY_COMPILE_TARGET_TYPE STATIC_LIBRARY)

if(NOT TENET_RISCV_ARCH)
  set(TENET_RISCV_ARCH rv32imac)
endif()
if(NOT TENET_RISCV_ABI)
  set(TENET_RISCV_ABI ilp32)
endif()
set(TENET_CPU_FLAGS "-march=${TENET_RISCV_ARCH} -mabi=${TENET_RISCV_ABI} -mcmodel=medany --specs=picolibc.specs")
set(CMAKE_C_FLAGS_INIT "${TENET_CPU_FLAGS} -ffp-contract=off -ffunction-sections -fdata-sections")
set(CMAKE_ASM_FLAGS_INIT "${TENET_CPU_FLAGS}")
set(CMAKE_EXE_LINKER_FLAGS_INIT "--oslib=semihost --crt0=semihost -Wl,--gc-sections")

set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
