# Firmware examples: one CMake project, one toolchain file per target board.
#
#   cmake -S firmware_examples -B build/fw-m4 \
#         -DCMAKE_TOOLCHAIN_FILE=firmware_examples/cortex-m4f-an386/toolchain.cmake \
#         [-DTENET_POLICY_HEADER=policy.h]
#   cmake --build build/fw-m4 -j1 && cmake --build build/fw-m4 --target run
#
# Configure writes the generated headers (policy copy, recorded observations, host-build
# actions) with `python3 -m tenet.codegen.mcu_data` (the project's environment), unless
# TENET_DATA_DIR points at a directory that already holds them. The policy defaults to the golden
# header data/tenet_policy.h. Images: tenet_fw.elf (bit-exact check) and tenet_bench.elf
# (instruction count).
cmake_minimum_required(VERSION 3.20)
project(tenet_firmware C)

if(NOT CMAKE_TOOLCHAIN_FILE)
  message(FATAL_ERROR "choose a target: -DCMAKE_TOOLCHAIN_FILE=firmware_examples/<target>/toolchain.cmake")
endif()
get_filename_component(TENET_FW_TARGET_DIR "${CMAKE_TOOLCHAIN_FILE}" DIRECTORY)
get_filename_component(TENET_FW_TARGET_DIR "${TENET_FW_TARGET_DIR}" ABSOLUTE BASE_DIR "${CMAKE_BINARY_DIR}")
get_filename_component(TENET_FW_TARGET "${TENET_FW_TARGET_DIR}" NAME)
include(${TENET_FW_TARGET_DIR}/target.cmake)

set(TENET_POLICY_HEADER "${CMAKE_CURRENT_SOURCE_DIR}/data/tenet_policy.h" CACHE FILEPATH
    "policy header (tenet-export output); default: the golden data/tenet_policy.h")
set(TENET_OBSERVATIONS "${CMAKE_CURRENT_SOURCE_DIR}/data/reach-v3.json" CACHE FILEPATH "recorded observations")
set(TENET_DATA_DIR "" CACHE PATH "directory with ready tenet_policy.h, tenet_obs.h, tenet_expected.h")
set(TENET_FW_BENCH_RUNS 16 CACHE STRING "inferences timed by tenet_bench.elf")

if(TENET_DATA_DIR)
  set(TENET_GEN_DIR "${TENET_DATA_DIR}")
else()
  set(TENET_GEN_DIR "${CMAKE_BINARY_DIR}/gen")
  find_program(TENET_PYTHON NAMES python3 REQUIRED)
  set(prepare ${TENET_PYTHON} -m tenet.codegen.mcu_data --firmware-dir ${CMAKE_CURRENT_SOURCE_DIR}
      --header ${TENET_POLICY_HEADER} --obs ${TENET_OBSERVATIONS} --out ${TENET_GEN_DIR})
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${TENET_POLICY_HEADER} ${TENET_OBSERVATIONS})
  execute_process(COMMAND ${prepare} RESULT_VARIABLE rc)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "python3 -m tenet.codegen.mcu_data failed (${rc}): is TENET_PYTHON (${TENET_PYTHON}) "
                        "the project's environment?")
  endif()
endif()

set(TENET_FW_WARNINGS -std=c99 -Wall -Wextra -Wpedantic -Werror)
function(tenet_firmware name)
  add_executable(${name} ${ARGN} ${TENET_FW_TARGET_SOURCES})
  set_target_properties(${name} PROPERTIES SUFFIX ".elf")
  target_include_directories(${name} PRIVATE ${TENET_GEN_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/common)
  target_compile_options(${name} PRIVATE ${TENET_FW_WARNINGS} -O2 -g
                         -fstack-usage -fcallgraph-info=su)
  target_compile_definitions(${name} PRIVATE TENET_FW_TARGET="${TENET_FW_TARGET}"
                             TENET_FW_BENCH_RUNS=${TENET_FW_BENCH_RUNS})
  target_link_options(${name} PRIVATE -T${TENET_FW_LINKER_SCRIPT} -L${TENET_FW_LINK_SEARCH}
                      -Wl,-Map=${CMAKE_BINARY_DIR}/${name}.map)
  file(GLOB included_scripts ${TENET_FW_LINK_SEARCH}/*.ld)
  set_property(TARGET ${name} APPEND PROPERTY LINK_DEPENDS ${TENET_FW_LINKER_SCRIPT} ${included_scripts})
endfunction()

tenet_firmware(tenet_fw common/main.c)
tenet_firmware(tenet_bench common/bench.c ${TENET_FW_BENCH_SOURCES})

# No-libc check image (Cortex-M): startup + policy + data, nothing else; exit status = mismatches.
set(TENET_FW_MIN_ELF "")
if(CMAKE_SYSTEM_PROCESSOR STREQUAL "arm")
  add_executable(tenet_min common/main_min.c common/arm_cortexm_min_startup.c)
  set_target_properties(tenet_min PROPERTIES SUFFIX ".elf")
  target_include_directories(tenet_min PRIVATE ${TENET_GEN_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/common)
  target_compile_options(tenet_min PRIVATE ${TENET_FW_WARNINGS} -O2 -g -fno-tree-loop-distribute-patterns) # no memcpy/memset calls
  target_link_options(tenet_min PRIVATE -nostdlib -T${TENET_FW_LINKER_SCRIPT} -L${TENET_FW_LINK_SEARCH}
                      -Wl,-Map=${CMAKE_BINARY_DIR}/tenet_min.map)
  target_link_libraries(tenet_min PRIVATE gcc)
  set_property(TARGET tenet_min APPEND PROPERTY LINK_DEPENDS ${TENET_FW_LINKER_SCRIPT})
  set(TENET_FW_MIN_ELF "$<TARGET_FILE:tenet_min>")
endif()

# runtime_c's kernel unit tests as images (-DTENET_FW_KERNEL_TESTS=ON; tests/test_mcu_kernels.py):
# the same sources ctest runs on the host, so the DSP and FPU paths are checked on the instructions
# themselves; each prints its checks, the PASSED line (with the int8 path) and its digest.
option(TENET_FW_KERNEL_TESTS "also build runtime_c/tests/test_kernels_{s8,f32}.c as images" OFF)
set(TENET_FW_KERNEL_JSON "")
if(TENET_FW_KERNEL_TESTS)
  get_filename_component(TENET_RUNTIME_DIR "${CMAKE_CURRENT_SOURCE_DIR}/../runtime_c" ABSOLUTE)
  foreach(kind s8 f32)
    tenet_firmware(tenet_kernels_${kind} ${TENET_RUNTIME_DIR}/tests/test_kernels_${kind}.c common/kernel_test_main.c)
    target_include_directories(tenet_kernels_${kind} PRIVATE ${TENET_RUNTIME_DIR})
    set_source_files_properties(${TENET_RUNTIME_DIR}/tests/test_kernels_${kind}.c PROPERTIES
                                COMPILE_DEFINITIONS main=tenet_kernel_main)
    string(APPEND TENET_FW_KERNEL_JSON "\"${kind}\": \"$<TARGET_FILE:tenet_kernels_${kind}>\", ")
  endforeach()
  string(REGEX REPLACE ", $" "" TENET_FW_KERNEL_JSON "${TENET_FW_KERNEL_JSON}")
endif()

add_custom_target(run COMMAND ${TENET_FW_QEMU} $<TARGET_FILE:tenet_fw> DEPENDS tenet_fw USES_TERMINAL)

# What the Python driver (tenet.codegen.mcu) needs to run and measure the images.
string(REPLACE ";" "\", \"" qemu_json "${TENET_FW_QEMU}")
file(GENERATE OUTPUT ${CMAKE_BINARY_DIR}/tenet_fw_target.json CONTENT "{
  \"target\": \"${TENET_FW_TARGET}\",
  \"qemu\": [\"${qemu_json}\"],
  \"fw_elf\": \"$<TARGET_FILE:tenet_fw>\",
  \"bench_elf\": \"$<TARGET_FILE:tenet_bench>\",
  \"min_elf\": \"${TENET_FW_MIN_ELF}\",
  \"kernel_elfs\": {${TENET_FW_KERNEL_JSON}},
  \"gen_dir\": \"${TENET_GEN_DIR}\",
  \"bench_runs\": ${TENET_FW_BENCH_RUNS}
}
")
