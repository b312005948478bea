// The readers fuzzed: valid scene files, checkpoints and shapes files, mutated at random with a fixed
// seed, must each end in a typed error (pilebed::Error or a subclass) or in a valid result — never a
// crash, a hang, another exception, or, for a damaged file, a state that differs from the good one.
//
// Counts per run (`make test`): 10,000 scene mutations (and 2,000 `--set` overrides), 1,000 file
// mutations (600 checkpoints, 400 shapes files). Nesting is drawn up to a million levels deep (log-uniform
// from 10), past the stack's reach of any recursive reader: as a tree up to kTreeDepth (this file's own
// copies and dumps of a tree recurse too), deeper only as text. PILEBED_FUZZ_SCALE=k multiplies every count;
// PILEBED_FUZZ_SEED changes the draws. A failure names the mutation, so that it can be replayed.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <csignal>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <unistd.h>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/base/error.hpp"
#include "core/engine/engine.hpp"
#include "core/io/checkpoint.hpp"
#include "core/io/h5.hpp"
#include "core/io/shapes_io.hpp"
#include "core/model/outline.hpp"
#include "core/model/scene.hpp"
#include "core/model/shape_fit.hpp"
#include "files.hpp"
#include "scenes.hpp"

#ifndef PILEBED_SOURCE_DIR
#define PILEBED_SOURCE_DIR "."
#endif

namespace fs = std::filesystem;
using nlohmann::json;
using namespace pilebed;
using namespace pilebed::testing;

namespace {

int scale() {
  const char* s = std::getenv("PILEBED_FUZZ_SCALE");
  const int k = s ? std::atoi(s) : 1;
  return k > 0 ? k : 1;
}

std::uint64_t seed() {
  const char* s = std::getenv("PILEBED_FUZZ_SEED");
  return s ? std::strtoull(s, nullptr, 10) : 20261216u;
}

// What is being tried, for the crash and hang handlers (async-signal-safe: a fixed buffer).
char g_current[512] = "";
void set_current(const std::string& what) {
  std::strncpy(g_current, what.c_str(), sizeof g_current - 1);
  g_current[sizeof g_current - 1] = '\0';
}

extern "C" void on_fatal(int sig) {
  const char* head = sig == SIGALRM ? "\nfuzz: hang (no answer in time) at: " : "\nfuzz: crash at: ";
  ssize_t r = ::write(2, head, std::strlen(head));
  r = ::write(2, g_current, std::strlen(g_current));
  r = ::write(2, "\n", 1);
  (void)r;
  std::signal(sig, SIG_DFL);
  std::raise(sig == SIGALRM ? SIGABRT : sig);
}

// Names the mutation on a crash or a hang of more than `seconds`. The handler runs on a stack of its own,
// so that a stack overflow is named too; the handlers before (a sanitizer's) come back at scope exit.
struct Watch {
  static constexpr int kSignals[] = {SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT, SIGALRM};
  std::vector<char> alt = std::vector<char>(1 << 16);
  stack_t old_stack{};
  struct sigaction old[std::size(kSignals)]{};
  explicit Watch(unsigned seconds) {
    stack_t ss{};
    ss.ss_sp = alt.data();
    ss.ss_size = alt.size();
    ::sigaltstack(&ss, &old_stack);
    struct sigaction sa{};
    sa.sa_handler = on_fatal;
    sa.sa_flags = SA_ONSTACK;
    sigemptyset(&sa.sa_mask);
    for (std::size_t i = 0; i < std::size(kSignals); ++i) ::sigaction(kSignals[i], &sa, &old[i]);
    ::alarm(seconds);
  }
  ~Watch() {
    ::alarm(0);
    for (std::size_t i = 0; i < std::size(kSignals); ++i) ::sigaction(kSignals[i], &old[i], nullptr);
    ::sigaltstack(&old_stack, nullptr);
  }
};

void spill(const std::string& p, const std::string& bytes) {
  std::ofstream(p, std::ios::binary | std::ios::trunc).write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

// How each trial ended.
struct Tally {
  long refused = 0, accepted = 0;
  std::vector<std::string> bad;  // unexpected ends, with the mutation
  void unexpected(const std::string& what) {
    if (bad.size() < 20) bad.push_back(what);
  }
};

// Runs one trial: a typed error counts as refused, `f` returning true as accepted; `f` returning false
// (a result that differs from the good one) and any other exception are unexpected. `what` may grow
// while `f` runs (the mutation is drawn inside it).
template <class F> void trial(Tally& t, const std::string& what, F&& f) {
  set_current(what);
  try {
    if (f()) ++t.accepted;
    else t.unexpected(what + ": accepted, but the result differs from the good one");
  } catch (const Error&) {
    ++t.refused;
  } catch (const std::exception& e) {
    t.unexpected(what + ": " + e.what() + " (not a pilebed error)");
  } catch (...) {
    t.unexpected(what + ": a non-standard exception");
  }
}

void report(const Tally& t, const char* what, long tried) {
  std::printf("fuzz %s: %ld tried, %ld refused with a typed error, %ld accepted, %zu unexpected\n", what, tried,
              t.refused, t.accepted, t.bad.size());
  for (const std::string& b : t.bad) ADD_FAILURE() << b;
  EXPECT_EQ(t.refused + t.accepted, tried);
}

// ---- scenes -----------------------------------------------------------------------------------------

// Deep nesting: a depth log-uniform in [10, 1e6], arrays ('[') or objects ('{': {"k": ...}) around 1.
constexpr std::size_t kTreeDepth = 1000;
constexpr const char* kDeepMark = "\x01nest";  // a stand-in's string: the mark, the kind, the depth

std::size_t nesting_depth(std::mt19937_64& rng) {
  return static_cast<std::size_t>(std::pow(10.0, std::uniform_real_distribution<double>(1.0, 6.0)(rng)));
}
char pick_kind(std::mt19937_64& rng) { return std::uniform_int_distribution<int>(0, 1)(rng) ? '[' : '{'; }

std::size_t g_deepest = 0;  // the deepest nesting written as text, for the report

std::string nested_text(char kind, std::size_t depth) {
  g_deepest = std::max(g_deepest, depth);
  std::string t;
  const std::string open = kind == '[' ? "[" : "{\"k\":";
  t.reserve(depth * (open.size() + 1) + 1);
  for (std::size_t i = 0; i < depth; ++i) t += open;
  t += '1';
  t.append(depth, kind == '[' ? ']' : '}');
  return t;
}

// The dumped text with each stand-in (still intact: a later mutation may have changed it into another
// string) replaced by its nesting; whether there was one.
bool expand_stand_ins(std::string& text) {
  const std::string mark = "\"\\u0001nest";  // how dump() writes kDeepMark, after the opening quote
  bool any = false;
  for (std::size_t p = text.find(mark); p != std::string::npos; p = text.find(mark, p + 1)) {
    const std::size_t k = p + mark.size(), d = k + 1;
    const std::size_t e = text.find_first_not_of("0123456789", d);
    if (k >= text.size() || (text[k] != '[' && text[k] != '{') || e == d || e == std::string::npos || text[e] != '"')
      continue;
    const std::string nest = nested_text(text[k], std::stoul(text.substr(d, e - d)));
    text.replace(p, e + 1 - p, nest);
    p += nest.size() - 1;
    any = true;
  }
  return any;
}

// Values that test types, ranges and sizes.
json odd_value(std::mt19937_64& rng) {
  std::uniform_int_distribution<int> pick(0, 27);
  switch (pick(rng)) {
    case 0: return nullptr;
    case 1: return true;
    case 2: return false;
    case 3: return 0;
    case 4: return -1;
    case 5: return 1;
    case 6: return 2147483648LL;
    case 7: return std::numeric_limits<std::int64_t>::min();
    case 8: return std::numeric_limits<std::uint64_t>::max();
    case 9: return 1.7976931348623157e308;
    case 10: return -1.7976931348623157e308;
    case 11: return 5e-324;
    case 12: return 0.5;
    case 13: return -0.0;
    case 14: return 1e-12;
    case 15: return "";
    case 16: return std::string(std::uniform_int_distribution<int>(1, 200000)(rng), 'x');
    case 17: return "elements";
    case 18: return "three";
    case 19: return "frozen";
    case 20: return json::array();
    case 21: return json::object();
    case 22: return json::array({1, 2, 3});
    case 23: return json{{"a", 1}};
    case 24:
    case 25: {  // deep nesting: a tree if shallow enough, else a stand-in that the text reader gets as text
      const char kind = pick_kind(rng);
      const std::size_t depth = nesting_depth(rng);
      const std::string stand_in = std::string(kDeepMark) + kind + std::to_string(depth);
      return depth <= kTreeDepth ? json::parse(nested_text(kind, depth)) : json(stand_in);
    }
    case 26: return "1e999";
    default: return std::string("\xff\xfe\x00z", 4);
  }
}

// Every value's location in a document: (container, key or index).
void locations(json& j, std::vector<std::pair<json*, std::string>>& out, int depth = 0) {
  if (depth > 8) return;
  if (j.is_object()) {
    for (auto it = j.begin(); it != j.end(); ++it) {
      out.push_back({&j, it.key()});
      locations(it.value(), out, depth + 1);
    }
  } else if (j.is_array()) {
    for (std::size_t i = 0; i < j.size(); ++i) {
      out.push_back({&j, "#" + std::to_string(i)});
      locations(j[i], out, depth + 1);
    }
  }
}

json& at(json& parent, const std::string& key) {
  return key[0] == '#' ? parent[std::stoul(key.substr(1))] : parent[key];
}

// One structural mutation of a valid document; returns what it did.
std::string mutate_tree(json& doc, std::mt19937_64& rng, const std::vector<std::string>& names) {
  std::vector<std::pair<json*, std::string>> loc;
  locations(doc, loc);
  std::uniform_int_distribution<int> op(0, 6);
  const int o = loc.empty() ? 2 : op(rng);
  const auto& [parent, key] = loc.empty() ? std::pair<json*, std::string>{&doc, ""}
                                          : loc[std::uniform_int_distribution<std::size_t>(0, loc.size() - 1)(rng)];
  switch (o) {
    case 0:
    case 1: {
      at(*parent, key) = odd_value(rng);
      return "set " + key + " to an odd value";
    }
    case 2: {
      json& target = loc.empty() ? doc : *parent;
      if (!target.is_object()) {
        target = odd_value(rng);
        return "replaced a container";
      }
      const std::string name = std::uniform_int_distribution<int>(0, 3)(rng) == 0
                                   ? std::string(std::uniform_int_distribution<int>(1, 5000)(rng), 'k')
                                   : names[std::uniform_int_distribution<std::size_t>(0, names.size() - 1)(rng)];
      target[name] = odd_value(rng);
      return "added member " + name.substr(0, 40);
    }
    case 3: {
      if (parent->is_object()) parent->erase(key);
      else parent->erase(std::stoul(key.substr(1)));
      return "removed " + key;
    }
    case 4: {
      json& v = at(*parent, key);
      if (v.is_number()) {
        const double f[] = {-1.0, 0.0, 1e10, 1e-10, 1e300, -1e300};
        v = v.get<double>() * f[std::uniform_int_distribution<int>(0, 5)(rng)];
        return "scaled number " + key;
      }
      v = json::array({v});
      return "wrapped " + key + " in an array";
    }
    case 5: {
      const auto& [p2, k2] = loc[std::uniform_int_distribution<std::size_t>(0, loc.size() - 1)(rng)];
      const json a = at(*parent, key);
      at(*parent, key) = at(*p2, k2);
      return "copied " + k2 + " over " + key + (a.is_null() ? "" : "");
    }
    default: {
      json& v = at(*parent, key);
      if (v.is_string()) v = v.get<std::string>() + std::string(std::uniform_int_distribution<int>(1, 64)(rng), '?');
      else v = std::to_string(v.is_number() ? v.get<double>() : 1.0);
      return "retyped " + key;
    }
  }
}

// One mutation of the text: byte flips, cuts, odd literals, runaway nesting.
std::string mutate_text(std::string& s, std::mt19937_64& rng) {
  auto pos = [&] { return std::uniform_int_distribution<std::size_t>(0, s.empty() ? 0 : s.size() - 1)(rng); };
  switch (std::uniform_int_distribution<int>(0, 5)(rng)) {
    case 0: {
      const std::size_t p = pos();
      if (!s.empty()) s[p] = static_cast<char>(s[p] ^ (1 << std::uniform_int_distribution<int>(0, 7)(rng)));
      return "flipped a bit at byte " + std::to_string(p);
    }
    case 1: {
      const std::size_t p = pos();
      s.resize(p);
      return "cut at byte " + std::to_string(p);
    }
    case 2: {
      const char* lit[] = {"NaN", "Infinity", "-Infinity", "1e999", "-1e999", "01", "0x10", "\"\\u0000\"", "1.", ".5",
                           "+1", "\"\\ud800\"", "tru", "[]", "{}", "9999999999999999999999999"};
      const std::string l = lit[std::uniform_int_distribution<int>(0, 15)(rng)];
      // Replace a number if there is one after a random point, else insert.
      const std::size_t p = s.find_first_of("0123456789", pos());
      if (p != std::string::npos) {
        const std::size_t e = s.find_first_not_of("0123456789.eE-+", p);
        s.replace(p, (e == std::string::npos ? s.size() : e) - p, l);
      } else {
        s.insert(pos(), l);
      }
      return "literal " + l;
    }
    case 3: {  // unclosed, or a whole nested value
      const std::size_t n = nesting_depth(rng), p = pos();
      if (std::uniform_int_distribution<int>(0, 1)(rng)) {
        s.insert(p, std::string(n, '['));
        return "inserted " + std::to_string(n) + " '['";
      }
      const char kind = pick_kind(rng);
      s.insert(p, nested_text(kind, n));
      return "inserted a value nested " + std::to_string(n) + " deep in '" + kind + "'";
    }
    case 4: {
      const std::size_t p = pos(), n = std::uniform_int_distribution<std::size_t>(1, 64)(rng);
      s.erase(p, n);
      return "deleted " + std::to_string(n) + " bytes at " + std::to_string(p);
    }
    default: {
      const std::size_t p = pos();
      s.insert(p, std::string(1, static_cast<char>(std::uniform_int_distribution<int>(0, 255)(rng))));
      return "inserted a byte at " + std::to_string(p);
    }
  }
}

void key_names(const json& j, std::vector<std::string>& out, const std::string& prefix = "") {
  if (!j.is_object()) return;
  for (auto it = j.begin(); it != j.end(); ++it) {
    out.push_back(it.key());
    if (!prefix.empty() || it.value().is_object()) key_names(it.value(), out, prefix + it.key() + ".");
  }
}

// An accepted scene must describe itself: written out and read again, it is the same scene.
bool round_trips(const Scene& s) {
  const json a = to_json(s);
  const json b = to_json(scene_from_json(a, "round trip"));
  return a == b;
}

}  // namespace

TEST(Fuzz, SceneFilesEndInATypedErrorOrAValidScene) {
  const Watch watch(600);
  const std::string dir = std::string(PILEBED_SOURCE_DIR) + "/workflows/scales/";
  std::vector<json> bases;
  for (const char* n : {"tiny.json", "demo.json", "paper.json"}) bases.push_back(json::parse(slurp(dir + n)));
  bases.push_back(to_json(default_scene()));
  std::vector<std::string> names;
  for (const json& b : bases) key_names(b, names);
  ASSERT_GT(names.size(), 30u);
  for (const json& b : bases) ASSERT_TRUE(round_trips(scene_from_json(b, "base"))) << b.dump();

  TempDir tmp("pilebed-fuzz-");
  std::mt19937_64 rng(seed());
  const long n = 10000L * scale();
  Tally t;
  long deep_trials = 0;
  g_deepest = 0;
  for (long i = 0; i < n; ++i) {
    json doc = bases[static_cast<std::size_t>(i) % bases.size()];
    const int rounds = std::uniform_int_distribution<int>(1, 4)(rng);
    std::string what = "scene mutation " + std::to_string(i) + " (seed " + std::to_string(seed()) + "):";
    for (int r = 0; r < rounds; ++r) what += " " + mutate_tree(doc, rng, names) + ";";
    std::string text = doc.dump(1, ' ', false, json::error_handler_t::replace);
    const bool deep = expand_stand_ins(text);  // nesting deeper than a tree here may be: only as text
    if (deep) what += " (nesting past " + std::to_string(kTreeDepth) + " levels, as text)";
    deep_trials += deep;
    if (i % 4 == 3 || deep) {
      // Through the file reader; every fourth with the text mutated too.
      if (i % 4 == 3) what += " " + mutate_text(text, rng);
      const std::string p = tmp / "scene.json";
      spill(p, text);
      trial(t, what, [&] { return round_trips(load_scene(p)); });
    } else {
      trial(t, what, [&] { return round_trips(scene_from_json(doc, "fuzz")); });
    }
  }
  report(t, "scene files", n);
  std::printf("fuzz scene files: %ld with a value nested past %zu levels (as text), the deepest %zu levels\n",
              deep_trials, kTreeDepth, g_deepest);
  EXPECT_GT(deep_trials, n / 100) << "the draws must reach past the tree's depth";
  EXPECT_GT(g_deepest, 500000u) << "the draws must reach a million levels";
  EXPECT_GT(t.refused, n / 4) << "most mutations should be refused";
  EXPECT_GT(t.accepted, 0) << "some mutations (unused keys' values, say) are harmless";
}

TEST(Fuzz, SetOverridesEndInATypedErrorOrAValidScene) {
  const Watch watch(300);
  const json base = json::parse(slurp(std::string(PILEBED_SOURCE_DIR) + "/workflows/scales/tiny.json"));
  std::vector<std::string> keys;
  for (auto it = base.begin(); it != base.end(); ++it) {
    keys.push_back(it.key());
    if (it.value().is_object())
      for (auto jt = it.value().begin(); jt != it.value().end(); ++jt) keys.push_back(it.key() + "." + jt.key());
  }
  keys.push_back("pile.no_such_key");
  keys.push_back("a.b.c.d");
  keys.push_back("");
  keys.push_back(".");
  keys.push_back("pile.");
  const std::vector<std::string> values = {"",      "1",     "-1",    "0",        "1e999",  "NaN",    "inf",
                                           "abc",   "\"x\"", "[1",    "{}",       "[]",     "null",   "true",
                                           "0.5",   "1e-300", "\"elements\"", "\"three\"", std::string(100000, '9'),
                                           "=",     "1=2",   "\"\\u0000\"", "[[[[[[[[[[[[[[[[[[[[1]]]]]]]]]]]]]]]]]]]]"};
  std::mt19937_64 rng(seed() + 1);
  const long n = 2000L * scale();
  Tally t;
  for (long i = 0; i < n; ++i) {
    std::vector<std::string> ov;
    const int k = std::uniform_int_distribution<int>(1, 3)(rng);
    for (int r = 0; r < k; ++r) {
      std::string key = keys[std::uniform_int_distribution<std::size_t>(0, keys.size() - 1)(rng)];
      std::string v = values[std::uniform_int_distribution<std::size_t>(0, values.size() - 1)(rng)];
      // One in ten: a value nested deep; one in twenty: a key path of as many parts.
      const int deep = std::uniform_int_distribution<int>(0, 19)(rng);
      if (deep < 2) v = nested_text(pick_kind(rng), nesting_depth(rng));
      if (deep == 2) {
        const std::size_t parts = nesting_depth(rng);
        key.reserve(2 * parts);
        for (std::size_t p = 1; p < parts; ++p) key += ".a";
      }
      ov.push_back(std::uniform_int_distribution<int>(0, 9)(rng) == 0 ? key + v : key + "=" + v);
    }
    std::string what = "override " + std::to_string(i) + ":";
    for (const std::string& o : ov)
      what += " --set " + o.substr(0, 60) + (o.size() > 60 ? "... (" + std::to_string(o.size()) + " bytes)" : "");
    trial(t, what, [&] { return round_trips(scene_from_json(base, "tiny", ov)); });
  }
  report(t, "--set overrides", n);
  EXPECT_GT(t.refused, n / 4);
}

// ---- files --------------------------------------------------------------------------------------------

namespace {

// Mutations of a valid HDF5 file; each returns what it did. `structural` ones go through the HDF5
// API (and may give the file fresh digests: an intact file with wrong content).
std::string mutate_file(const std::string& good_bytes, const std::string& path, const std::vector<std::string>& objects,
                        const std::function<void(const h5::File&)>& reseal, std::mt19937_64& rng) {
  std::string b = good_bytes;
  auto pos = [&] { return std::uniform_int_distribution<std::size_t>(0, b.size() - 1)(rng); };
  const int op = std::uniform_int_distribution<int>(0, 9)(rng);
  std::string what;
  if (op <= 3) {  // a run of flipped or random bytes
    const std::size_t p = pos(), n = std::uniform_int_distribution<std::size_t>(1, 64)(rng);
    const bool invert = op % 2 == 0;
    for (std::size_t i = p; i < std::min(b.size(), p + n); ++i)
      b[i] = invert ? static_cast<char>(~b[i]) : static_cast<char>(std::uniform_int_distribution<int>(0, 255)(rng));
    what = (invert ? "inverted " : "randomised ") + std::to_string(n) + " bytes at " + std::to_string(p);
  } else if (op == 4) {
    const std::size_t p = pos();
    b[p] = static_cast<char>(b[p] ^ (1 << std::uniform_int_distribution<int>(0, 7)(rng)));
    what = "one bit at byte " + std::to_string(p);
  } else if (op == 5) {
    const std::size_t p = pos();
    b.resize(p);
    what = "cut at byte " + std::to_string(p);
  } else if (op == 6) {
    const std::size_t p = pos() & ~std::size_t{4095};
    for (std::size_t i = p; i < std::min(b.size(), p + 4096); ++i) b[i] = 0;
    what = "zeroed the 4 KiB block at " + std::to_string(p);
  }
  spill(path, b);
  if (op <= 6) return what;

  // Structural: through the HDF5 API.
  const std::string obj = objects[std::uniform_int_distribution<std::size_t>(0, objects.size() - 1)(rng)];
  const bool fresh = std::uniform_int_distribution<int>(0, 1)(rng) == 1;
  h5::File f = h5::File::open_rw(path);
  const std::size_t slash = obj.rfind('/');
  const h5::Group parent = slash == 0 ? static_cast<const h5::Group&>(f) : f.open_group(obj.substr(1, slash - 1));
  const std::string name = obj.substr(slash + 1);
  if (op == 7) {
    parent.remove(name);
    what = "removed " + obj;
  } else if (op == 8) {
    const bool is_group = f.open(obj.substr(1)).is_group();
    if (!is_group) {
      const h5::Shape s = parent.shape(name);
      const std::int64_t n0 = s.empty() ? 1 : s[0];
      parent.remove(name);
      switch (std::uniform_int_distribution<int>(0, 3)(rng)) {
        case 0: parent.write(name, std::vector<std::int32_t>(static_cast<std::size_t>(n0), 7)); what = "int32 " + obj; break;
        case 1: parent.write(name, std::vector<double>(static_cast<std::size_t>(n0 + 1), 0.5)); what = "longer " + obj; break;
        case 2: parent.write_string(name, "text"); what = "string " + obj; break;
        default: parent.write(name, std::vector<double>(static_cast<std::size_t>(2 * n0), -1.0), {n0, 2}); what = "2-D " + obj; break;
      }
    } else {
      parent.remove(name);
      parent.write(name, std::vector<double>{1.0});
      what = "a dataset in place of group " + obj;
    }
  } else {
    const h5::Object o = f.open(obj.substr(1));
    const std::vector<std::string> attrs = o.attr_names();
    if (attrs.empty()) {
      o.write_attr("extra", 1.0);
      what = "an extra attribute on " + obj;
    } else {
      const std::string a = attrs[std::uniform_int_distribution<std::size_t>(0, attrs.size() - 1)(rng)];
      switch (std::uniform_int_distribution<int>(0, 2)(rng)) {
        case 0: o.write_attr(a, 1.5); break;
        case 1: o.write_attr(a, std::string("wrong")); break;
        default: o.write_attr(a, std::int64_t{-1}); break;
      }
      what = "retyped attribute " + obj + "@" + a;
    }
  }
  if (fresh) {
    reseal(f);
    what += " (fresh digests)";
  }
  f.close();
  if (fresh) h5::reseal_file(path);
  return what;
}

// The HDF5 objects (not attributes) of a file, by path.
std::vector<std::string> objects_of(const std::string& path) {
  std::vector<std::string> out;
  for (const std::string& p : h5::File::open_read(path).list_contents())
    if (p.find('@') == std::string::npos) out.push_back(p);
  return out;
}

World fuzz_world() {
  const ContactParams soil = law(1e7, 2.5e6, 2000, 500, 0.5);
  World w = dense_bed(8, 6, 0.04, 0.05, 2640, soil, 1e-4, true, 5);
  w.params.skin = 5e-4;
  advance(w, 300);
  const int body = w.add_body(BodyKind::Kinematic, 0.4, 1.02, 0, 0, 0, {}, {}, {}, {});
  for (int side = 0; side < 2; ++side) {
    Segment s;
    s.body = body;
    s.end_ax = s.end_bx = side ? 0.1 : -0.1;
    s.end_ay = 0;
    s.end_by = -0.4;
    s.half_t = 0.011;
    s.tip_at_b = true;
    s.inner_left = side == 0;
    w.add_segment(s);
  }
  w.bvy[w.body_slot[body]] = -1.0;
  advance(w, 200);
  return w;
}

}  // namespace

TEST(Fuzz, DamagedCheckpointsAreRefusedOrReadAsTheGoodState) {
  const Watch watch(900);
  TempDir tmp("pilebed-fuzz-");
  const std::string good = tmp / "good.h5";
  StageState st;
  st.meta = {{"case", "fuzz"}, {"piles", {0}}};
  st.series["tip_force"] = {0.0, 1.5, -2.25};
  st.series["depth"] = {0.1, 0.2, 0.3};
  write_checkpoint(good, fuzz_world(), make_provenance("install", "scene:fuzz", "xxh64:00000000000000ff", 3), st);
  const std::string bytes = slurp(good);
  const auto good_digests = content_digests(good, "/pilebed");
  ASSERT_GT(good_digests.size(), 60u);
  // The module's objects, and every fourth of the views (which a restart does not read).
  std::vector<std::string> objects;
  int view = 0;
  for (const std::string& o : objects_of(good))
    if (o.rfind("/pilebed", 0) == 0 || view++ % 4 == 0) objects.push_back(o);
  auto reseal = [](const h5::File& f) {
    h5::seal_tree(f.open_group("pilebed"));
    f.write_attr(h5::kDigestAttr, f.content_digest());
  };

  std::mt19937_64 rng(seed() + 2);
  const long n = 600L * scale();
  Tally t;
  const std::string p = tmp / "m.h5", again = tmp / "again.h5";
  for (long i = 0; i < n; ++i) {
    std::string what = "checkpoint mutation " + std::to_string(i) + ": ";
    trial(t, what, [&] {
      what += mutate_file(bytes, p, objects, reseal, rng);
      set_current(what);
      const Checkpoint c = read_checkpoint(p, "install");
      // Accepted: the state must be the good one (a harmless change: a view, unused padding), unless
      // the file was changed on purpose and given fresh digests.
      write_checkpoint(again, c.world, c.provenance, c.state);
      return what.find("fresh digests") != std::string::npos || content_digests(again, "/pilebed") == good_digests;
    });
  }
  report(t, "checkpoints", n);
  EXPECT_GT(t.refused, n / 2);
}

TEST(Fuzz, DamagedShapesFilesAreRefusedOrReadAsTheGoodSet) {
  const Watch watch(900);
  TempDir tmp("pilebed-fuzz-");
  ShapeSet s;
  OutlineGenSpec g;
  g.count = 4;
  g.vertices = 40;
  g.seed = 3;
  s.outlines = generate_outlines(g);
  s.options.seed = 4;
  s.options.population = 8;
  s.options.max_generations = 5;
  s.options.restarts = 1;
  s.options.polish_rounds = 1;
  s.options.polish_iterations = 20;
  s.fits = fit_shapes(s.outlines, s.options);
  s.source = "generator";
  s.generator = g;
  s.provenance = make_provenance("fit", "", "", 4);
  s.provenance.created = "2026-01-01T00:00:00Z";
  const std::string good = tmp / "good.h5";
  write_shapes(good, s);
  const std::string bytes = slurp(good);
  const auto good_digests = content_digests(good, "/");
  ASSERT_GT(good_digests.size(), 20u);
  const std::vector<std::string> objects = objects_of(good);
  auto reseal = [](const h5::File& f) { h5::seal_tree(f); };

  std::mt19937_64 rng(seed() + 3);
  const long n = 400L * scale();
  Tally t;
  const std::string p = tmp / "m.h5", again = tmp / "again.h5";
  for (long i = 0; i < n; ++i) {
    std::string what = "shapes mutation " + std::to_string(i) + ": ";
    trial(t, what, [&] {
      what += mutate_file(bytes, p, objects, reseal, rng);
      set_current(what);
      ShapeSet r = read_shapes(p);
      read_shape_templates(p);
      write_shapes(again, r);
      return what.find("fresh digests") != std::string::npos || content_digests(again, "/") == good_digests;
    });
  }
  report(t, "shapes files", n);
  EXPECT_GT(t.refused, n / 2);
}
