"""Statistics over beds: mean, sample standard deviation and the 95% confidence interval of the mean by
Student's t with n − 1 degrees of freedom, as core/base/stats.cpp computes them for `pilebed-query … --ensemble`
(read those from the index, `Index.ensemble()`; this is for numbers the index does not pool)."""
from __future__ import annotations

import math
import statistics
from dataclasses import dataclass
from typing import Iterable, Optional


def t975(dof: int) -> float:
    """The two-sided 95% Student t factor for `dof` degrees of freedom."""
    from scipy.stats import t as student_t
    return float(student_t.ppf(0.975, dof))


@dataclass(frozen=True)
class Summary:
    n: int
    mean: Optional[float]
    sd: Optional[float]
    ci_low: Optional[float]
    ci_high: Optional[float]

    @property
    def half_width(self) -> Optional[float]:
        return None if self.ci_low is None or self.mean is None else self.mean - self.ci_low


def summarize(values: Iterable[Optional[float]]) -> Summary:
    """None values are left out; one value has a mean and no spread; none has nothing."""
    v = [float(x) for x in values if x is not None and math.isfinite(float(x))]
    n = len(v)
    if n == 0:
        return Summary(0, None, None, None, None)
    m = statistics.mean(v)
    if n == 1:
        return Summary(1, m, None, None, None)
    sd = statistics.stdev(v)
    h = t975(n - 1) * sd / math.sqrt(n)
    return Summary(n, m, sd, m - h, m + h)


def mean_sd(values: Iterable[Optional[float]], sd_of_one: float = float("nan")) -> "tuple[float, float]":
    """(mean, sample standard deviation) of the finite values by plain sums, in the order given (the arithmetic
    the validation records were made with: their tables keep their digits); (nan, nan) without values, and
    `sd_of_one` as the spread of a single value."""
    v = [float(x) for x in values if x is not None and math.isfinite(float(x))]
    if not v:
        return float("nan"), float("nan")
    m = sum(v) / len(v)
    return m, (math.sqrt(sum((x - m) ** 2 for x in v) / (len(v) - 1)) if len(v) > 1 else sd_of_one)
