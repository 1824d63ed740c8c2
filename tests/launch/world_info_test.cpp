// World discovery from (fake) launcher environments, the SLURM singleton
// check and GPU mapping: pure functions, no MPI.
#include <gtest/gtest.h>

#include "launch/world_info.h"

namespace chimera::launch {
namespace {

TEST(WorldInfo, PlainProcessIsAWorldOfOne) {
  auto info = discover_world(map_env({}));
  EXPECT_EQ(info.launcher, Launcher::kSingle);
  EXPECT_EQ(info.rank, 0);
  EXPECT_EQ(info.world_size, 1);
  EXPECT_FALSE(info.needs_mpi());
}

TEST(WorldInfo, ReadsOpenMpiVariables) {
  auto info = discover_world(map_env({{"OMPI_COMM_WORLD_SIZE", "8"},
                                      {"OMPI_COMM_WORLD_RANK", "5"},
                                      {"OMPI_COMM_WORLD_LOCAL_SIZE", "4"},
                                      {"OMPI_COMM_WORLD_LOCAL_RANK", "1"}}));
  EXPECT_EQ(info.launcher, Launcher::kMpirun);
  EXPECT_EQ(info.rank, 5);
  EXPECT_EQ(info.world_size, 8);
  EXPECT_EQ(info.local_rank, 1);
  EXPECT_EQ(info.local_world_size, 4);
  EXPECT_TRUE(info.needs_mpi());
}

TEST(WorldInfo, OpenMpiWinsOverSlurmInsideAnAllocation) {
  auto info = discover_world(map_env({{"OMPI_COMM_WORLD_SIZE", "2"},
                                      {"OMPI_COMM_WORLD_RANK", "1"},
                                      {"SLURM_NTASKS", "16"},
                                      {"SLURM_PROCID", "0"}}));
  EXPECT_EQ(info.launcher, Launcher::kMpirun);
  EXPECT_EQ(info.world_size, 2);
  EXPECT_EQ(info.rank, 1);
}

TEST(WorldInfo, ReadsSlurmVariables) {
  auto info = discover_world(map_env({{"SLURM_NTASKS", "16"},
                                      {"SLURM_PROCID", "9"},
                                      {"SLURM_LOCALID", "1"},
                                      {"SLURM_NTASKS_PER_NODE", "4"}}));
  EXPECT_EQ(info.launcher, Launcher::kSlurm);
  EXPECT_EQ(info.rank, 9);
  EXPECT_EQ(info.world_size, 16);
  EXPECT_EQ(info.local_rank, 1);
  EXPECT_EQ(info.local_world_size, 4);
}

TEST(WorldInfo, RejectsMalformedValuesNamingTheVariable) {
  try {
    discover_world(map_env({{"OMPI_COMM_WORLD_SIZE", "two"}, {"OMPI_COMM_WORLD_RANK", "0"}}));
    FAIL() << "no exception";
  } catch (const LaunchError& e) {
    EXPECT_NE(std::string(e.what()).find("OMPI_COMM_WORLD_SIZE"), std::string::npos) << e.what();
  }
  EXPECT_THROW(discover_world(map_env({{"SLURM_NTASKS", "4"}, {"SLURM_PROCID", "4"}})), LaunchError);
  EXPECT_THROW(discover_world(map_env({{"OMPI_COMM_WORLD_SIZE", "2"}})), LaunchError);  // no rank
}

TEST(WorldInfo, RefusesSlurmSingletons) {
  // srun -n 4 without MPI wiring: each task initializes MPI as a world of one.
  auto info = discover_world(map_env({{"SLURM_NTASKS", "4"}, {"SLURM_PROCID", "2"}}));
  try {
    check_world_consistency(info, /*mpi_rank=*/0, /*mpi_world_size=*/1);
    FAIL() << "singletons accepted";
  } catch (const LaunchError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("SLURM_NTASKS=4"), std::string::npos) << what;
    EXPECT_NE(what.find("singleton"), std::string::npos) << what;
    EXPECT_NE(what.find("--mpi=pmix"), std::string::npos) << what;
  }
  EXPECT_NO_THROW(check_world_consistency(info, 2, 4));
}

TEST(WorldInfo, ChecksTheWorldSizeTheJobWasSizedFor) {
  auto info = discover_world(map_env({{"OMPI_COMM_WORLD_SIZE", "2"}, {"OMPI_COMM_WORLD_RANK", "0"},
                                      {"CHIMERA_EXPECT_WORLD_SIZE", "8"}}));
  EXPECT_EQ(info.expected_world_size, 8);
  try {
    check_world_consistency(info, 0, 2);
    FAIL() << "wrong size accepted";
  } catch (const LaunchError& e) {
    EXPECT_NE(std::string(e.what()).find("CHIMERA_EXPECT_WORLD_SIZE=8"), std::string::npos) << e.what();
  }
  // A single task under SLURM needs no MPI; many do.
  EXPECT_FALSE(discover_world(map_env({{"SLURM_NTASKS", "1"}, {"SLURM_PROCID", "0"}})).needs_mpi());
  EXPECT_TRUE(discover_world(map_env({{"SLURM_NTASKS", "2"}, {"SLURM_PROCID", "0"}})).needs_mpi());
  EXPECT_TRUE(discover_world(map_env({{"OMPI_COMM_WORLD_SIZE", "1"}, {"OMPI_COMM_WORLD_RANK", "0"}})).needs_mpi());
}

TEST(WorldInfo, RefusesAnMpirunOfAnotherMpi) {
  auto info = discover_world(map_env({{"OMPI_COMM_WORLD_SIZE", "2"}, {"OMPI_COMM_WORLD_RANK", "1"}}));
  EXPECT_THROW(check_world_consistency(info, 0, 1), LaunchError);
  EXPECT_NO_THROW(check_world_consistency(info, 1, 2));
}

TEST(WorldInfo, OneGpuPerProcess) {
  EXPECT_EQ(select_cuda_device(0, 1, 0, std::nullopt), -1);  // no GPU: CPU
  EXPECT_EQ(select_cuda_device(3, 4, 4, std::nullopt), 3);
  EXPECT_EQ(select_cuda_device(1, 2, 8, std::nullopt), 1);
  // SLURM binds one GPU per task: every task sees device 0.
  EXPECT_EQ(select_cuda_device(3, 4, 1, std::string("3")), 0);
  EXPECT_THROW(select_cuda_device(2, 4, 2, std::string("0,1")), LaunchError);
  EXPECT_EQ(select_cuda_device(3, 4, 2, std::string("0,1"), /*share_gpus=*/true), 1);  // CHIMERA_SKIP_GPU_CHECK=1
}

}  // namespace
}  // namespace chimera::launch
