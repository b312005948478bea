#include "core/base/progress.hpp"

#include <sys/resource.h>

#include <unistd.h>

#include <algorithm>
#include <cmath>

namespace pilebed {
namespace {

constexpr double kBarRedrawS = 0.2;   // a bar faster than this only costs terminal time
constexpr double kLogEveryS = 10.0;   // log mode: at least one line per this long
constexpr std::int64_t kLogPct = 10;  // log mode: and one at every such step of the percentage
constexpr int kBarWidth = 28;

}  // namespace

Progress::Progress(std::string label, std::int64_t total, std::int64_t done0, Mode mode, std::FILE* out)
    : label_(std::move(label)), total_(std::max<std::int64_t>(total, 0)), done0_(done0), mode_(mode), out_(out) {
  if (mode_ == Mode::Auto) mode_ = (out_ && ::isatty(::fileno(out_))) ? Mode::Bar : Mode::Log;
  if (!out_) mode_ = Mode::Off;
  t0_ = last_draw_ = Clock::now();
  const std::int64_t pct = total_ > 0 ? 100 * done0_ / total_ : 0;
  next_pct_ = (pct / kLogPct + 1) * kLogPct;
  if (mode_ == Mode::Log && done0_ > 0) note("[" + label_ + "] resuming at " + std::to_string(done0_) + "/" +
                                            std::to_string(total_));
}

Progress::~Progress() {
  if (!finished_) finish();
}

double Progress::since_start() const { return std::chrono::duration<double>(Clock::now() - t0_).count(); }

std::string Progress::format_duration(double s) {
  if (!(s >= 0) || !std::isfinite(s) || s > 1e8) return "--:--";
  const long t = static_cast<long>(std::lround(s));
  char buf[32];
  if (t >= 3600) std::snprintf(buf, sizeof buf, "%ld:%02ld:%02ld", t / 3600, (t / 60) % 60, t % 60);
  else std::snprintf(buf, sizeof buf, "%ld:%02ld", t / 60, t % 60);
  return buf;
}

std::string Progress::status_line(std::int64_t done, double elapsed) const {
  const double frac = total_ > 0 ? static_cast<double>(done) / static_cast<double>(total_) : 1.0;
  const double rate = elapsed > 0 ? static_cast<double>(done - done0_) / elapsed : 0.0;
  const double eta = rate > 0 ? static_cast<double>(total_ - done) / rate : -1.0;
  char buf[160];
  std::snprintf(buf, sizeof buf, "%3.0f%% %lld/%lld steps, %.4g steps/s, elapsed %s, ETA %s", 100 * frac,
                static_cast<long long>(done), static_cast<long long>(total_), rate, format_duration(elapsed).c_str(),
                format_duration(eta).c_str());
  return "[" + label_ + "] " + buf;
}

void Progress::draw_bar(std::int64_t done) {
  const double frac = total_ > 0 ? std::clamp(static_cast<double>(done) / static_cast<double>(total_), 0.0, 1.0) : 1.0;
  const int fill = static_cast<int>(frac * kBarWidth);
  std::string bar(static_cast<std::size_t>(fill), '#');
  bar.append(static_cast<std::size_t>(kBarWidth - fill), '.');
  // \r and "erase to end of line": the next draw overwrites this one in place.
  std::fprintf(out_, "\r%s |%s|\x1b[K", status_line(done, since_start()).c_str(), bar.c_str());
  std::fflush(out_);
  bar_visible_ = true;
}

void Progress::update(std::int64_t done) {
  if (mode_ == Mode::Off || finished_) return;
  last_done_ = done;
  const Clock::time_point now = Clock::now();
  const double since_draw = std::chrono::duration<double>(now - last_draw_).count();
  if (mode_ == Mode::Bar) {
    if (since_draw < kBarRedrawS) return;
    last_draw_ = now;
    draw_bar(done);
    return;
  }
  const std::int64_t pct = total_ > 0 ? 100 * done / total_ : 100;
  if (since_draw < kLogEveryS && pct < next_pct_) return;
  if (pct >= next_pct_) next_pct_ = (pct / kLogPct + 1) * kLogPct;
  last_draw_ = now;
  std::fprintf(out_, "%s\n", status_line(done, since_start()).c_str());
  std::fflush(out_);
}

void Progress::note(const std::string& line) {
  if (mode_ == Mode::Off) return;
  if (bar_visible_) std::fprintf(out_, "\r\x1b[K");
  std::fprintf(out_, "%s\n", line.c_str());
  if (bar_visible_ && last_done_ >= 0) draw_bar(last_done_);
  std::fflush(out_);
}

void Progress::finish() {
  if (finished_) return;
  finished_ = true;
  if (mode_ == Mode::Off) return;
  const std::int64_t done = last_done_ >= 0 ? last_done_ : done0_;
  if (mode_ == Mode::Bar) {
    draw_bar(done);
    std::fprintf(out_, "\n");
  } else {
    std::fprintf(out_, "%s\n", status_line(done, since_start()).c_str());
  }
  std::fflush(out_);
}

double peak_resident_mib() {
  struct rusage u {};
  if (::getrusage(RUSAGE_SELF, &u) != 0) return 0;
  return static_cast<double>(u.ru_maxrss) / 1024.0;  // Linux reports KiB
}

}  // namespace pilebed
