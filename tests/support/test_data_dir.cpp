#include "support/test_data_dir.hpp"

const char* clam::test::data_dir() { return CLAM_TEST_FIXTURES_PATH; }
