# TeNet C side: kernel unit tests (ctest) and a host harness for one generated policy header.
#
#   cmake -S . -B build [-DTENET_POLICY_HEADER=path/policy.h]
#   cmake --build build -j1
#   ctest --test-dir build --output-on-failure
#
# Without TENET_POLICY_HEADER only the kernel tests build. With it, also
#   libtenet_policy.so   the header behind a plain C ABI (what tenet.codegen.host loads)
#   tenet_policy_bench   the policy called in a C loop: `tenet_policy_bench [calls [repeats]]`
# and ctest checks that header: NaN/Inf observations give finite actions in [-1, 1], -O2 and
# -O3 builds give bit-identical actions, and so does a GNU-mode build without -ffp-contract=off
# (the header turns contraction off itself).
cmake_minimum_required(VERSION 3.16)
project(tenet_runtime C)

set(TENET_POLICY_HEADER "" CACHE FILEPATH "a header written by tenet-export (optional)")
set(TENET_POLICY_NAME "" CACHE STRING "its --name prefix (default: read from the header)")
option(TENET_NATIVE "compile for this CPU (-march=native)" ON)

set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

# -ffp-contract=off: no fused multiply-add, so every build gives the same bits as the reference.
set(TENET_WARN -Wall -Wextra -Wpedantic -Werror)
set(TENET_FP -ffp-contract=off -fno-fast-math)
if(TENET_NATIVE)
  list(APPEND TENET_FP -march=native)
endif()
set(RUNTIME_DIR ${CMAKE_CURRENT_SOURCE_DIR}/runtime_c)

enable_testing()

# ---- kernel unit tests --------------------------------------------------------------------
foreach(opt O2 O3)
  add_executable(test_kernels_f32_${opt} ${RUNTIME_DIR}/tests/test_kernels_f32.c)
  target_include_directories(test_kernels_f32_${opt} PRIVATE ${RUNTIME_DIR})
  target_compile_options(test_kernels_f32_${opt} PRIVATE -${opt} ${TENET_WARN} ${TENET_FP})
  add_test(NAME kernels_f32_${opt} COMMAND test_kernels_f32_${opt})
  set_tests_properties(kernels_f32_${opt} PROPERTIES PASS_REGULAR_EXPRESSION "TENET KERNEL TESTS PASSED")
endforeach()
add_test(NAME kernels_f32_O2_O3_bit_identical
         COMMAND ${CMAKE_COMMAND} -DA=$<TARGET_FILE:test_kernels_f32_O2> -DB=$<TARGET_FILE:test_kernels_f32_O3>
                 -P ${RUNTIME_DIR}/tests/compare_digests.cmake)

# int8: one test source, built as every kernel path; all must print the same digest.
#   O2            the portable loop (-DTENET_S8_NO_SIMD -DTENET_S8_NO_HOST), -O2
#   O3            this build's flags at -O3 (with TENET_NATIVE: the host's SIMD path)
#   native        -O3 -march=native whatever TENET_NATIVE says: on x86 with AVX-512 VNNI the
#                 vpdpbusd intrinsics (the test prints the path it ran)
#   dsp_emulated  the SXTB16/SMLAD loop on host emulations of the instructions (TENET_S8_EMULATE_DSP)
#   host_*        the blocked host loop of 64-bit hosts without AVX-512 VNNI (TENET_S8_NO_SIMD), as
#                 compilers auto-vectorise it (TENET_S8_FORCE_HOST): -march=native, haswell (AVX2)
#                 and x86-64 (SSE2) when the compiler accepts the flag
#   avx2_O2/O3    the AVX2 intrinsics (vpmaddubsw + vpmaddwd) of x86 hosts without AVX-512:
#                 -mavx2 -mfma -mno-avx512f, where the compiler accepts it and this CPU has AVX2
#   avxvnni       the same loop on AVX-VNNI's 256-bit vpdpbusd (-mavxvnni), where this CPU has it
include(CheckCCompilerFlag)
set(_s8_variants O2 O3 native dsp_emulated host_native)
foreach(_arch haswell x86-64)
  string(MAKE_C_IDENTIFIER "${_arch}" _arch_id)
  check_c_compiler_flag(-march=${_arch} TENET_CC_MARCH_${_arch_id})
  if(TENET_CC_MARCH_${_arch_id})
    list(APPEND _s8_variants host_${_arch_id})
    set(_s8_march_host_${_arch_id} ${_arch})
  endif()
endforeach()
set(_s8_march_host_native native)
# x86 SIMD variants run only where this CPU has the instructions (Linux: /proc/cpuinfo flags).
set(_cpu_flags "")
if(EXISTS /proc/cpuinfo)
  file(STRINGS /proc/cpuinfo _cpu_flags LIMIT_COUNT 1 REGEX "^flags")
endif()
check_c_compiler_flag("-mavx2 -mfma -mno-avx512f" TENET_CC_AVX2)
if(TENET_CC_AVX2 AND _cpu_flags MATCHES " avx2( |$)")
  list(APPEND _s8_variants avx2_O2 avx2_O3)
  set(_s8_flags_avx2_O2 -O2 -mavx2 -mfma -mno-avx512f)
  set(_s8_flags_avx2_O3 -O3 -mavx2 -mfma -mno-avx512f)
  check_c_compiler_flag("-mavx2 -mfma -mavxvnni -mno-avx512f" TENET_CC_AVXVNNI)
  if(TENET_CC_AVXVNNI AND _cpu_flags MATCHES " avx_vnni( |$)")
    list(APPEND _s8_variants avxvnni)
    set(_s8_flags_avxvnni -O3 -mavx2 -mfma -mavxvnni -mno-avx512f)
  endif()
endif()
foreach(variant ${_s8_variants})
  add_executable(test_kernels_s8_${variant} ${RUNTIME_DIR}/tests/test_kernels_s8.c)
  target_include_directories(test_kernels_s8_${variant} PRIVATE ${RUNTIME_DIR})
  if(variant STREQUAL "dsp_emulated")
    target_compile_options(test_kernels_s8_${variant} PRIVATE -O2 ${TENET_WARN} ${TENET_FP})
    target_compile_definitions(test_kernels_s8_${variant} PRIVATE TENET_S8_EMULATE_DSP)
  elseif(variant STREQUAL "O2")
    target_compile_options(test_kernels_s8_${variant} PRIVATE -O2 ${TENET_WARN} ${TENET_FP})
    target_compile_definitions(test_kernels_s8_${variant} PRIVATE TENET_S8_NO_SIMD TENET_S8_NO_HOST)
  elseif(variant MATCHES "^host_")
    target_compile_options(test_kernels_s8_${variant} PRIVATE -O3 ${TENET_WARN} -ffp-contract=off -fno-fast-math
                           -march=${_s8_march_${variant}})
    target_compile_definitions(test_kernels_s8_${variant} PRIVATE TENET_S8_NO_SIMD TENET_S8_FORCE_HOST)
  elseif(variant MATCHES "^avx")
    target_compile_options(test_kernels_s8_${variant} PRIVATE ${_s8_flags_${variant}} ${TENET_WARN}
                           -ffp-contract=off -fno-fast-math)
  elseif(variant STREQUAL "native")
    target_compile_options(test_kernels_s8_${variant} PRIVATE -O3 ${TENET_WARN} -ffp-contract=off -fno-fast-math
                           -march=native)
  else()
    target_compile_options(test_kernels_s8_${variant} PRIVATE -${variant} ${TENET_WARN} ${TENET_FP})
  endif()
  add_test(NAME kernels_s8_${variant} COMMAND test_kernels_s8_${variant})
  set(_s8_pass "TENET KERNEL TESTS PASSED")
  if(variant MATCHES "^avx2_")  # the path asked for, not a fallback
    set(_s8_pass "TENET KERNEL TESTS PASSED~~~ \\(int8, path avx2\\)")
  elseif(variant STREQUAL "avxvnni")
    set(_s8_pass "TENET KERNEL TESTS PASSED~~~ \\(int8, path avx-vnni\\)")
  endif()
  set_tests_properties(kernels_s8_${variant} PROPERTIES PASS_REGULAR_EXPRESSION "${_s8_pass}")
endforeach()
foreach(other ${_s8_variants})
  if(other STREQUAL "O2")
    continue()
  endif()
  add_test(NAME kernels_s8_portable_${other}_bit_identical
           COMMAND ${CMAKE_COMMAND} -DA=$<TARGET_FILE:test_kernels_s8_O2> -DB=$<TARGET_FILE:test_kernels_s8_${other}>
                   -P ${RUNTIME_DIR}/tests/compare_digests.cmake)
endforeach()

# ---- host harness for one generated header ------------------------------------------------
if(TENET_POLICY_HEADER)
  get_filename_component(_header "${TENET_POLICY_HEADER}" ABSOLUTE)
  if(NOT EXISTS "${_header}")
    message(FATAL_ERROR "TENET_POLICY_HEADER '${_header}' does not exist")
  endif()
  set(_name "${TENET_POLICY_NAME}")
  if(NOT _name)
    file(STRINGS "${_header}" _act_line REGEX "^static inline void [A-Za-z][A-Za-z0-9_]*_act(_task)?\\((size_t task, )?const float \\*obs")
    if(NOT _act_line)
      message(FATAL_ERROR "'${_header}' is not a tenet-export header (no <name>_act function)")
    endif()
    string(REGEX REPLACE "^static inline void ([A-Za-z][A-Za-z0-9_]*)_act(_task)?\\(.*" "\\1" _name "${_act_line}")
  endif()
  file(STRINGS "${_header}" _bank_line REGEX "^static inline void ${_name}_act_task\\(")
  string(TOUPPER "${_name}" _NAME)
  set(_cfg_dir ${CMAKE_CURRENT_BINARY_DIR}/harness_config)
  if(_bank_line)  # a policy bank: task 0 stands for the plain act
    set(_act_defs "#define TENET_HARNESS_ACT(obs, act) ${_name}_act_task(0, (obs), (act))\n"
                  "#define TENET_HARNESS_ACT_TASK ${_name}_act_task\n#define TENET_HARNESS_TASK_COUNT ${_NAME}_TASK_COUNT\n")
  else()
    set(_act_defs "#define TENET_HARNESS_ACT ${_name}_act\n")
  endif()
  file(WRITE ${_cfg_dir}/tenet_harness_config.h
       "#include \"${_header}\"\n"
       ${_act_defs}
       "#define TENET_HARNESS_OBS_DIM ${_NAME}_OBS_DIM\n"
       "#define TENET_HARNESS_ACT_DIM ${_NAME}_ACT_DIM\n"
       "#define TENET_HARNESS_PARAM_COUNT ${_NAME}_PARAM_COUNT\n")
  message(STATUS "TeNet policy header: ${_header} (name ${_name})")

  add_library(tenet_policy SHARED ${RUNTIME_DIR}/harness/policy_shlib.c)
  set_target_properties(tenet_policy PROPERTIES C_VISIBILITY_PRESET hidden)
  target_include_directories(tenet_policy PRIVATE ${_cfg_dir} ${RUNTIME_DIR}/harness)
  target_compile_options(tenet_policy PRIVATE -O3 ${TENET_WARN} ${TENET_FP})
  set_property(TARGET tenet_policy APPEND PROPERTY OBJECT_DEPENDS "${_header}")

  foreach(opt O2 O3)
    if(opt STREQUAL "O3")
      set(_exe tenet_policy_bench)
    else()
      set(_exe tenet_policy_bench_${opt})
    endif()
    add_executable(${_exe} ${RUNTIME_DIR}/harness/policy_bench.c)
    target_include_directories(${_exe} PRIVATE ${_cfg_dir} ${RUNTIME_DIR}/harness)
    target_compile_options(${_exe} PRIVATE -${opt} ${TENET_WARN} ${TENET_FP})
    set_property(TARGET ${_exe} APPEND PROPERTY OBJECT_DEPENDS "${_header}")
  endforeach()
  # The header's own float contract: built in GNU C mode (gcc contracts a * b + c there) and
  # without -ffp-contract=off, it must still give the bits of the flagged build.
  add_executable(tenet_policy_bench_no_fp_flag ${RUNTIME_DIR}/harness/policy_bench.c)
  target_include_directories(tenet_policy_bench_no_fp_flag PRIVATE ${_cfg_dir} ${RUNTIME_DIR}/harness)
  set(_no_fp_flag -O3 ${TENET_WARN})
  if(TENET_NATIVE)
    list(APPEND _no_fp_flag -march=native)
  endif()
  target_compile_options(tenet_policy_bench_no_fp_flag PRIVATE ${_no_fp_flag})
  set_target_properties(tenet_policy_bench_no_fp_flag PROPERTIES C_EXTENSIONS ON)
  set_property(TARGET tenet_policy_bench_no_fp_flag APPEND PROPERTY OBJECT_DEPENDS "${_header}")
  add_test(NAME policy_finite_clipped_actions COMMAND tenet_policy_bench --check)
  add_test(NAME policy_float_contract_without_the_flag
           COMMAND ${CMAKE_COMMAND} -DA=$<TARGET_FILE:tenet_policy_bench_O2>
                   -DB=$<TARGET_FILE:tenet_policy_bench_no_fp_flag> -P ${RUNTIME_DIR}/tests/compare_digests.cmake)
  add_test(NAME policy_O2_O3_bit_identical
           COMMAND ${CMAKE_COMMAND} -DA=$<TARGET_FILE:tenet_policy_bench_O2> -DB=$<TARGET_FILE:tenet_policy_bench>
                   -P ${RUNTIME_DIR}/tests/compare_digests.cmake)
  add_test(NAME policy_bench_smoke COMMAND tenet_policy_bench 1000 3)
  set_tests_properties(policy_bench_smoke PROPERTIES PASS_REGULAR_EXPRESSION "us_per_call_median")
endif()
