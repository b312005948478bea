#pragma once
// Everything about piles in one include, for the stage mains and the tests: the layout (model), the
// measurements (measure) and the stage phases (phases).
#include "core/model/pile_layout.hpp"
#include "core/measure/pile_forces.hpp"
#include "core/phases/pile_phases.hpp"
#include "core/phases/stage_meta.hpp"
