# Board description read by ../CMakeLists.txt: sources, linker script, how QEMU runs the image.
set(TENET_FW_TARGET_SOURCES ${CMAKE_CURRENT_LIST_DIR}/../common/arm_cortexm_startup.c)
set(TENET_FW_BENCH_SOURCES ${CMAKE_CURRENT_LIST_DIR}/../common/arm_systick_counter.c)
set(TENET_FW_LINKER_SCRIPT ${CMAKE_CURRENT_LIST_DIR}/link.ld)
set(TENET_FW_LINK_SEARCH ${CMAKE_CURRENT_LIST_DIR}/../common) # for INCLUDE arm_cortexm_sections.ld
set(TENET_FW_QEMU qemu-system-arm -M mps2-an386 -nographic -monitor none -serial none
    -semihosting-config enable=on,target=native -kernel)
