// unique_display_names: only names shared by several models change, and they get the folder
// they were given as (or the whole path where those folders are equal too).
#include <gtest/gtest.h>

#include <stdexcept>

#include "trainer/eval/model_names.h"

namespace chimera::trainer {
namespace {

using Names = std::vector<std::string>;

TEST(UniqueDisplayNames, DistinctNamesStayAsTheyAre) {
  EXPECT_EQ(unique_display_names({"LBHT (teacher)", "Chimera (ours)", "Kinaema"},
                                 {"runs/teacher", "runs/chimera", "runs/kinaema"}),
            (Names{"LBHT (teacher)", "Chimera (ours)", "Kinaema"}));
}

TEST(UniqueDisplayNames, SharedNamesGetTheirFolder) {
  EXPECT_EQ(unique_display_names({"LBHT (teacher)", "Chimera (ours)", "Chimera (ours)", "Kinaema"},
                                 {"r/teacher", "r/chimera/", "r/chimera-lambda-0.01", "r/kinaema"}),
            (Names{"LBHT (teacher)", "Chimera (ours) [chimera]", "Chimera (ours) [chimera-lambda-0.01]", "Kinaema"}));
}

TEST(UniqueDisplayNames, EqualFoldersFallBackToTheWholePath) {
  EXPECT_EQ(unique_display_names({"Kinaema", "Kinaema", "Kinaema"}, {"a/kinaema", "b/kinaema", "b/seed2"}),
            (Names{"Kinaema [a/kinaema]", "Kinaema [b/kinaema]", "Kinaema [seed2]"}));
}

TEST(UniqueDisplayNames, CountsMustMatch) {
  EXPECT_THROW(unique_display_names({"Kinaema"}, {}), std::invalid_argument);
}

}  // namespace
}  // namespace chimera::trainer
