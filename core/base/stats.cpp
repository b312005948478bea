#include "core/base/stats.hpp"

#include <boost/math/distributions/students_t.hpp>
#include <cmath>
#include <limits>

namespace pilebed {

double student_t_quantile(double p, double dof) {
  return boost::math::quantile(boost::math::students_t_distribution<double>(dof), p);
}

Summary summarize(std::span<const double> samples, double confidence) {
  constexpr double nan = std::numeric_limits<double>::quiet_NaN();
  Summary s;
  s.n = samples.size();
  if (s.n == 0) return {0, nan, nan, nan, nan};
  double sum = 0;
  for (const double x : samples) sum += x;
  s.mean = sum / static_cast<double>(s.n);
  if (s.n == 1) {
    s.sd = s.ci_low = s.ci_high = nan;
    return s;
  }
  double ss = 0;
  for (const double x : samples) ss += (x - s.mean) * (x - s.mean);
  s.sd = std::sqrt(ss / static_cast<double>(s.n - 1));
  const double half = student_t_quantile(0.5 + 0.5 * confidence, static_cast<double>(s.n - 1)) * s.sd /
                      std::sqrt(static_cast<double>(s.n));
  s.ci_low = s.mean - half;
  s.ci_high = s.mean + half;
  return s;
}

}  // namespace pilebed
