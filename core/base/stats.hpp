#pragma once
// Statistics over an ensemble of beds: one value per bed, a mean and how far it can be trusted.
#include <cstddef>
#include <span>

namespace pilebed {

// Mean, sample standard deviation (n − 1) and the two-sided confidence interval of the mean by Student's
// t over n independent samples: mean ± t_{(1+confidence)/2, n−1} · sd / √n. The samples are summed in the
// order given, so the same samples give the same bits. With n = 1 the spread and the interval are NaN
// (one bed says nothing about the next); with n = 0 everything is NaN.
struct Summary {
  std::size_t n = 0;
  double mean = 0, sd = 0, ci_low = 0, ci_high = 0;
};
Summary summarize(std::span<const double> samples, double confidence = 0.95);

// The p-quantile of Student's t distribution with `dof` degrees of freedom (Boost.Math).
double student_t_quantile(double p, double dof);

}  // namespace pilebed
