#pragma once
// The typed configuration tree, one header per area, defaults = the paper's
// values (DESIGN.md §4-5).
#include "trainer/config/data_config.h"
#include "trainer/config/eval_config.h"
#include "trainer/config/model_config.h"
#include "trainer/config/checkpoint_config.h"
#include "trainer/config/distributed_config.h"
#include "trainer/config/monitoring_config.h"
#include "trainer/config/train_config.h"
#include "trainer/config/validation_config.h"
