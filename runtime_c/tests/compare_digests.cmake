# ctest helper: run two builds of the same program with --digest and require equal output
# (used to show that -O2 and -O3 builds compute bit-identical results).
execute_process(COMMAND ${A} --digest OUTPUT_VARIABLE da RESULT_VARIABLE ra OUTPUT_STRIP_TRAILING_WHITESPACE)
execute_process(COMMAND ${B} --digest OUTPUT_VARIABLE db RESULT_VARIABLE rb OUTPUT_STRIP_TRAILING_WHITESPACE)
if(NOT ra EQUAL 0 OR NOT rb EQUAL 0)
  message(FATAL_ERROR "digest run failed: ${A} -> ${ra}, ${B} -> ${rb}")
endif()
if(NOT da STREQUAL db)
  message(FATAL_ERROR "results differ: ${A} gives ${da}, ${B} gives ${db}")
endif()
message(STATUS "identical digests ${da}")
