#pragma once
// Ensemble views of the index: the study's Table 2 and the group ratios over every bed of a scale,
// as mean, sample standard deviation and a 95% confidence interval of the mean (Student's t over the
// beds, n − 1 degrees of freedom; core/base/stats.hpp). One bed is one draw of the random packing: these
// views say what survives another bed. results_schema/index.md documents the columns.
#include "core/io/index.hpp"

namespace pilebed {

// One row per (scale, case, quantity): quantity is R_t (= R_p + R_s, as the study's Table 2 sums it),
// R_p, R_s, R_p_over_R_t (R_p / (R_p + R_s)) or R_t_ratio (to the single open pile of the same bed).
// Columns: scale, case_name, quantity, beds, seeds, mean, sd, ci95_low, ci95_high (NULL where fewer
// than two beds have the quantity).
Table ensemble_table2(const Index& index);

// One row per (scale, quantity): the three-pile open and closed ratios (R_p + R_s and full R_t), and
// their paired difference open − closed over the beds that have both: the open and closed ratios are
// distinguishable at 95% where that difference's interval excludes zero. Same columns, less case_name.
Table ensemble_ratios(const Index& index);

}  // namespace pilebed
