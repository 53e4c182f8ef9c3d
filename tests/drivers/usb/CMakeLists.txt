sta_add_test_binary(sta_test_usb SOURCES usb_test.cpp LIBS sta_usb sta_test_fake_v4l2 sta_icd)
