#pragma once
// Progress of a long loop on stderr: a redrawn bar with rate and ETA when stderr is a terminal,
// and plain log lines otherwise (every ~10 s or 10 %), so that a log file or a `make -j` transcript
// holds a few readable lines instead of thousands of carriage returns.
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <string>

namespace pilebed {

class Progress {
 public:
  enum class Mode { Auto, Bar, Log, Off };  // Auto: Bar if the stream is a terminal, else Log

  // `done0` is where a resumed run starts: rates and ETAs count only the work done here.
  Progress(std::string label, std::int64_t total, std::int64_t done0 = 0, Mode mode = Mode::Auto,
           std::FILE* out = stderr);
  ~Progress();
  Progress(const Progress&) = delete;
  Progress& operator=(const Progress&) = delete;

  // Cheap when nothing is due (one clock read), so it may be called every step.
  void update(std::int64_t done);
  // A line of its own (a checkpoint written, a warning) that leaves the bar intact.
  void note(const std::string& line);
  // Final line (100 % or where it stopped); called by the destructor if not called before.
  void finish();

  Mode mode() const { return mode_; }

  // "1:02:03" / "2:03" / "--:--" for an unknown time.
  static std::string format_duration(double seconds);
  // The text of one report, without terminal control: used by both modes, and by tests.
  std::string status_line(std::int64_t done, double elapsed_s) const;

 private:
  using Clock = std::chrono::steady_clock;
  double since_start() const;
  void draw_bar(std::int64_t done);
  std::string label_;
  std::int64_t total_, done0_, last_done_ = -1, next_pct_ = 0;
  Mode mode_;
  std::FILE* out_;
  Clock::time_point t0_, last_draw_;
  bool finished_ = false, bar_visible_ = false;
};

// The largest resident memory this process has held so far, MiB (getrusage: the kernel's high-water mark).
double peak_resident_mib();

}  // namespace pilebed
