sta_add_test_binary(sta_test_icd SOURCES icd_loader_test.cpp icd_copy_test.cpp yaml_reader_test.cpp LIBS sta_icd)
