// `chimera bench --json` output (trainer/bench/bench_report.h): valid JSON whatever a string holds
// (profile summaries carry kernel names with quotes, tabs, angle brackets).
#include "trainer/bench/bench_report.h"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <sstream>

namespace chimera::bench {
namespace {

TEST(BenchReport, JsonHoldsAnyStringAndTheNumbers) {
  Report report;
  const std::string awkward = "void k<\"a\\b\">\tx\ny\x01z";
  report.add("student-step").set("variant", awkward).set("batch", int64_t{32}).set("median_ms", 1.5);
  std::ostringstream os;
  report.print_json(os);
  const auto parsed = nlohmann::json::parse(os.str());  // throws on invalid JSON
  ASSERT_EQ(parsed.size(), 1u);
  EXPECT_EQ(parsed[0]["case"], "student-step");
  EXPECT_EQ(parsed[0]["variant"], awkward);
  EXPECT_EQ(parsed[0]["batch"], 32);
  EXPECT_DOUBLE_EQ(parsed[0]["median_ms"].get<double>(), 1.5);
}

}  // namespace
}  // namespace chimera::bench
