#pragma once
// Where the test fixtures are: tests/fixtures of the source tree. The path is compiled into one
// object (test_data_dir.cpp, part of clam_doctest_main) rather than given to every test as a
// flag: an absolute path in each test's command line would make every fresh clone's build miss
// ccache (scripts/test).
namespace clam::test {
const char* data_dir();
}
#define CLAM_TEST_DATA_DIR (::clam::test::data_dir())
