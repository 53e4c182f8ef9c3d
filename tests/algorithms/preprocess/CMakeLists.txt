sta_add_test_binary(sta_test_preprocess
  SOURCES hdr_merge_test.cpp flat_field_test.cpp tonemap_test.cpp undistort_test.cpp exposure_control_test.cpp frame_statistics_test.cpp rim_contrast_test.cpp
  LIBS sta_preprocess sta_icd opencv_imgproc)
# The same cases on the x86-64 baseline path of the dispatched loops, and on the AVX2 path
# (what an AVX2-only CPU such as the bench's EPYC runs; an AVX-512 CPU runs the AVX-512 path
# above): all must pass, with the same figures.
add_test(NAME sta_test_preprocess.baseline_isa COMMAND sta_test_preprocess)
set_tests_properties(sta_test_preprocess.baseline_isa PROPERTIES ENVIRONMENT STA_SIMD_DISABLE_AVX2=1)
add_test(NAME sta_test_preprocess.avx2_isa COMMAND sta_test_preprocess)
set_tests_properties(sta_test_preprocess.avx2_isa PROPERTIES ENVIRONMENT STA_SIMD_DISABLE_AVX512=1)
