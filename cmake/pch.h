// Precompiled header shared by every Chimera target: LibTorch is by far the
// heaviest include, and parsing it once instead of per file makes 2-core builds
// bearable. Only put stable third-party headers here.
#pragma once
#include <torch/torch.h>
