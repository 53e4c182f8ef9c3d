# Runs the sta binary (sta-sim for a capture, sta-localize on it): build `sta` first. And the
# preprocessing of localize_capture in process (its per-camera table cache), the OS dispatch's
# options, view and prior check, the tag boards' dispatch and sta bench-localize on them.
sta_add_test_binary(sta_test_localize_tool
  SOURCES localize_tool_test.cpp preprocessor_cache_test.cpp os_localize_test.cpp tag_localize_test.cpp bench_localize_test.cpp
  LIBS sta_localize sta_capture sta_icd opencv_imgcodecs
  TIMEOUT 600)

# sta-eval on copies of simulated captures (sta-sim, then sta-eval): build `sta` first.
sta_add_test_binary(sta_test_eval_tool
  SOURCES eval_tool_test.cpp os_eval_test.cpp tag_eval_test.cpp
  LIBS sta_localize sta_capture sta_icd
  TIMEOUT 600)

# Campaigns split into shards (sta sim dataset --shard, sta eval --shard) and merged (sta eval
# --merge) against the unsharded run, byte for byte: build `sta` first.
sta_add_test_binary(sta_test_eval_shards
  SOURCES eval_shard_test.cpp
  LIBS sta_capture
  TIMEOUT 600)
