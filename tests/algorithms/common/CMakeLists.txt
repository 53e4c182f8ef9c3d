sta_add_test_binary(sta_test_estimation
  SOURCES hungarian_test.cpp conic_fit_test.cpp circle_pnp_test.cpp circle_pnp_calibration_test.cpp blurred_edge_fit_test.cpp
    edge_circle_test.cpp pose_outliers_test.cpp pose_status_test.cpp stage_trace_test.cpp blob_stats_test.cpp box_mean_test.cpp parallel_test.cpp
    dbscan_test.cpp
  LIBS sta_estimation sta_icd Threads::Threads)
# The dispatched loops of the edge circle, its fit and the box mean stop at AVX2, which the
# cases above take on any AVX2 CPU: their value tests (bit for bit against the scalar
# definitions) also on the x86-64 baseline path.
add_test(NAME sta_test_estimation.baseline_isa COMMAND sta_test_estimation --gtest_filter=BlurredEdgeFit.*:EdgeCircle.*:BoxMean.*)
set_tests_properties(sta_test_estimation.baseline_isa PROPERTIES ENVIRONMENT STA_SIMD_DISABLE_AVX2=1)
