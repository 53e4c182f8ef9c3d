sta_add_test_binary(protocol_dds_test SOURCES dds_test.cpp messages_test.cpp command_dictionary_test.cpp LIBS sta_dds TIMEOUT 60 LABELS dds)
