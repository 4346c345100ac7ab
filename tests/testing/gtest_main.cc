// gtest main that reseeds the C PRNG before every test, so tests do not depend on order.
#include <gtest/gtest.h>

#include <cstdlib>

namespace {
class Reseed : public ::testing::EmptyTestEventListener {
  void OnTestStart(const ::testing::TestInfo&) override { std::srand(12345); }
};
}  // namespace

int main(int argc, char** argv) {
  ::testing::InitGoogleTest(&argc, argv);
  ::testing::UnitTest::GetInstance()->listeners().Append(new Reseed);
  return RUN_ALL_TESTS();
}
