# models/: encoders, teacher, student, decoders, losses, pose math. LibTorch only.
# The pose maths (pose.cpp) are a target of their own: data/ (the simulator, the batch builder)
# needs them and nothing else of the models.
add_library(chimera_pose STATIC pose.cpp)
target_link_libraries(chimera_pose PUBLIC chimera_base)
chimera_use_pch(chimera_pose)
chimera_add_library(chimera_models DEPS chimera_pose EXCLUDE "/models/pose\\.cpp$")
