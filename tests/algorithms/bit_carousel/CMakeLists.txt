sta_add_test_binary(sta_test_bit_carousel
  SOURCES bit_carousel_test.cpp stages_test.cpp
  LIBS sta_bit_carousel sta_icd)
