# Board description read by ../CMakeLists.txt: sources, linker script, how QEMU runs the image.
set(TENET_FW_TARGET_SOURCES "")  # startup: picolibc's crt0-semihost (see toolchain.cmake)
set(TENET_FW_BENCH_SOURCES ${CMAKE_CURRENT_LIST_DIR}/riscv_counter.c)
set(TENET_FW_LINKER_SCRIPT ${CMAKE_CURRENT_LIST_DIR}/link.ld)
set(TENET_FW_LINK_SEARCH ${CMAKE_CURRENT_LIST_DIR})
set(TENET_FW_QEMU qemu-system-riscv32 -M virt -bios none -nographic -monitor none -serial none
    -semihosting-config enable=on,target=native -kernel)
