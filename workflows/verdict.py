"""The one rule by which pilebed's records judge the study's trends (README, validation records, the report,
the band of drawings). Over n beds, the 95 % confidence interval of a mean is Student's t with n − 1 degrees
of freedom, m ± t(0.975, n − 1) · s / √n, and:

- a value the study gives (the open group ratio 0.81) is *consistent* when it lies inside that interval and
  *contradicted* when it lies outside; a range the study gives (R_p/R_t of the single open pile, 0.85–0.90)
  is *consistent* when it meets the interval and *contradicted* when the two are disjoint;
- a difference the study reports by its sign (closed ratio below open, R_s of the closed pile above the open
  one's), paired within each bed, is *reproduced* when its interval excludes zero with the study's sign,
  *contradicted* when it excludes zero with the other sign, and *undecided* otherwise;
- with fewer than two beds there is no interval, and every verdict is *undecided*.

The interval's half-width is always given beside the verdict: a wide interval is consistent with much.
"""
import math
import os
import sys
from typing import Iterable, NamedTuple, Optional, Tuple, Union

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "python", "src"))
from pilebed import reference  # noqa: E402
from pilebed.stats import t975  # noqa: E402

RULE = ("95% confidence interval of the mean over the beds (Student's t, n − 1 degrees of freedom); a study "
        "value is consistent when inside it (a range: when the two meet), contradicted when outside; a "
        "difference (paired per bed) is reproduced when its interval excludes zero with the study's sign, "
        "contradicted when it excludes zero with the other sign, undecided otherwise; one bed: undecided")


class Interval(NamedTuple):
    n: int
    mean: float
    lo: float
    hi: float
    half: float


def interval(values: Iterable[Optional[float]]) -> Interval:
    """The mean of the finite values and its 95 % Student-t interval (nan bounds below two values)."""
    v = [float(x) for x in values if x is not None and math.isfinite(float(x))]
    n = len(v)
    if n == 0:
        return Interval(0, math.nan, math.nan, math.nan, math.nan)
    m = sum(v) / n
    if n < 2:
        return Interval(n, m, math.nan, math.nan, math.nan)
    sd = math.sqrt(sum((x - m) ** 2 for x in v) / (n - 1))
    h = t975(n - 1) * sd / math.sqrt(n)
    return Interval(n, m, m - h, m + h, h)


def value(values: Iterable[Optional[float]], study: Union[float, Tuple[float, float]]) -> Tuple[Interval, str]:
    """Judge a value: study is one number or a (low, high) range."""
    iv = interval(values)
    if iv.n < 2:
        return iv, "undecided"
    lo, hi = (study, study) if isinstance(study, (int, float)) else study
    return iv, ("consistent" if iv.lo <= hi and lo <= iv.hi else "contradicted")


def difference(values: Iterable[Optional[float]], study_sign: int) -> Tuple[Interval, str]:
    """Judge a difference paired per bed whose sign the study reports (+1 or −1)."""
    if study_sign not in (1, -1):
        raise ValueError(f"verdict.difference: study_sign must be +1 or -1, got {study_sign}")
    iv = interval(values)
    if iv.n < 2:
        return iv, "undecided"
    if iv.lo > 0 or iv.hi < 0:
        return iv, ("reproduced" if (iv.lo > 0) == (study_sign > 0) else "contradicted")
    return iv, "undecided"


def text(iv: Interval, d: int = 2, scale: float = 1.0, sign: bool = False) -> str:
    """'m [lo, hi] (± h)' for a table cell; the mean alone with one bed."""
    if iv.n == 0:
        return "–"
    f = f"{{:+,.{d}f}}" if sign else f"{{:,.{d}f}}"
    if iv.n < 2:
        return f.format(scale * iv.mean) + " (1 bed)"
    return (f.format(scale * iv.mean) + f" [{scale * iv.lo:,.{d}f}, {scale * iv.hi:,.{d}f}]"
            + f" (± {scale * iv.half:,.{d}f})")


# The study's trends (its Table 2 and text), each as (key, what, the study's value, kind, how a bed gives it).
# A bed is {case: {"R_p": N/m, "R_s": N/m, "ratio": (R_p + R_s) over the single open pile's on that bed}}.
def _share(b):
    s = b["single_open"]
    return s["R_p"] / (s["R_p"] + s["R_s"])


_SHARE = reference.RP_OVER_RT_SINGLE
_GO, _GC = reference.GROUP_RATIO["three_open"], reference.GROUP_RATIO["three_closed"]
_RS = reference.TABLE2["three_closed"]["R_s"] - reference.TABLE2["three_open"]["R_s"]
TRENDS = [
    ("tip_share", "R_p/(R_p + R_s) of the single open pile", f"{_SHARE[0]:.2f}–{_SHARE[1]:.2f}", _SHARE, "value", _share,
     2, 1.0),
    ("open_ratio", "open group ratio (R_p + R_s)", f"{_GO:.2f}", _GO, "value", lambda b: b["three_open"]["ratio"], 2, 1.0),
    ("closed_ratio", "closed group ratio (R_p + R_s)", f"{_GC:.2f}", _GC, "value", lambda b: b["three_closed"]["ratio"], 2,
     1.0),
    ("closed_below_open", "closed group ratio below open (open − closed)", f"{_GO - _GC:+.2f}", 1, "difference",
     lambda b: b["three_open"]["ratio"] - b["three_closed"]["ratio"], 2, 1.0),
    ("closed_shaft_above", "R_s of the closed centre pile above the open one's (closed − open, kN/m)", f"{_RS:+,}", 1,
     "difference", lambda b: b["three_closed"]["R_s"] - b["three_open"]["R_s"], 0, 1e-3),
]


def trends(beds):
    """Every trend judged over the beds that have its cases: a list of dicts (key, what, study, cell, half,
    verdict, n, mean, lo, hi; cell and half in the trend's unit and digits)."""
    out = []
    for key, what, study_text, study, kind, get, d, scale in TRENDS:
        vals = []
        for b in beds:
            try:
                vals.append(get(b))
            except (KeyError, ZeroDivisionError):
                continue
        iv, verdict = value(vals, study) if kind == "value" else difference(vals, study)
        out.append({"key": key, "what": what, "study": study_text, "kind": kind, "n": iv.n,
                    "mean": scale * iv.mean, "lo": scale * iv.lo, "hi": scale * iv.hi, "half": scale * iv.half,
                    "cell": text(iv, d, scale, sign=kind == "difference") if iv.n else "–",
                    "verdict": verdict if iv.n else "not run"})
    return out


def beds_to_decide(values: Iterable[Optional[float]], limit: int = 1000) -> Optional[int]:
    """How many beds an ensemble needs for the interval of a difference to exclude zero, if the mean and sample
    spread of these beds are the truth: the least n with t(0.975, n − 1) · s / √n < |mean| (None below two
    values, or a zero mean; 2 when the spread is zero)."""
    iv = interval(values)
    if iv.n < 2 or not math.isfinite(iv.mean) or iv.mean == 0:
        return None
    v = [float(x) for x in values if x is not None and math.isfinite(float(x))]
    sd = math.sqrt(sum((x - iv.mean) ** 2 for x in v) / (len(v) - 1))
    for n in range(2, limit + 1):
        if t975(n - 1) * sd / math.sqrt(n) < abs(iv.mean):
            return n
    return limit
