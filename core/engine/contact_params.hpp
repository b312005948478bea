#pragma once
// The contact laws and the parameters of one pair of materials (SPEC §2): the registry a law is entered
// in. Each law is an evaluator (contact_law.hpp: its parameters, a scalar evaluation, a four-lane one);
// here it has its id, its name and its rows of kContactFields. Every module that stores, reads, checks or
// combines pair parameters (the checkpoint, the material JSON, the material table, the deposition's plan,
// the critical step) walks these rows instead of naming fields, so a new law's parameters reach all of
// them from here.
#include <cmath>
#include <cstdint>
#include <string_view>

namespace pilebed {

// The normal law of a pair. The id is what a checkpoint stores (`materials/law`): append, never renumber.
enum class ContactLaw : std::int32_t { linear = 0, hertz = 1 };
inline constexpr int kContactLaws = 2;
inline constexpr const char* kContactLawNames[kContactLaws] = {"linear", "hertz"};

inline constexpr const char* law_name(ContactLaw l) { return kContactLawNames[static_cast<int>(l)]; }
// The law of a name ("linear", "hertz"); false if there is none.
inline bool law_from_name(std::string_view s, ContactLaw* out) {
  for (int i = 0; i < kContactLaws; ++i)
    if (s == kContactLawNames[i]) {
      *out = static_cast<ContactLaw>(i);
      return true;
    }
  return false;
}

// Every law's parameters side by side; a law reads its own (kContactFields says which) and leaves the
// others at zero. The tangential part (ks, cs, mu) is every law's: an incremental spring with a dashpot
// and a Coulomb cap.
struct ContactParams {
  double kn = 0;  // linear: normal spring, N/m (per metre of thickness)
  double ks = 0;  // tangential spring, N/m
  double cn = 0;  // linear: normal dashpot, N·s/m
  double cs = 0;  // tangential dashpot, N·s/m
  double mu = 0;  // Coulomb coefficient tan(phi), -
  double E = 0;   // hertz: the pair's effective modulus E*, 1/E* = (1 − ν_a²)/E_a + (1 − ν_b²)/E_b, Pa
  double en = 0;  // hertz: the normal restitution coefficient its dashpot is set for, -
  ContactLaw law = ContactLaw::linear;
};

inline constexpr unsigned law_bit(ContactLaw l) { return 1u << static_cast<int>(l); }
inline constexpr unsigned kEveryLaw = (1u << kContactLaws) - 1;

// What a value must be, and how the default rule between two materials of one role combines theirs.
enum class FieldCheck { positive, non_negative, unit_interval };  // > 0, >= 0, in (0, 1]
enum class FieldCombine { series, mean, min, harmonic };           // ab/(a+b), (a+b)/2, min, 2ab/(a+b)

struct ContactField {
  const char* name;  // key in material JSON and dataset name in a checkpoint's /pilebed/materials
  const char* unit;  // checkpoint unit attribute (nullptr: dimensionless)
  double ContactParams::*member;
  unsigned laws;     // bit per law that reads it
  FieldCheck check;
  FieldCombine combine;
  const char* expected;  // what an error says the value must be
};

// In checkpoint order. The linear law's fields are every file's (schema version 3 had them all); another
// law's are written where some pair uses that law.
inline constexpr ContactField kContactFields[] = {
    {"kn", "N m-1", &ContactParams::kn, law_bit(ContactLaw::linear), FieldCheck::positive, FieldCombine::series,
     "a normal spring > 0 N/m"},
    {"ks", "N m-1", &ContactParams::ks, kEveryLaw, FieldCheck::non_negative, FieldCombine::series,
     "a tangential spring >= 0 N/m"},
    {"cn", "N s m-1", &ContactParams::cn, law_bit(ContactLaw::linear), FieldCheck::non_negative, FieldCombine::mean,
     "a normal dashpot >= 0 N*s/m"},
    {"cs", "N s m-1", &ContactParams::cs, kEveryLaw, FieldCheck::non_negative, FieldCombine::mean,
     "a tangential dashpot >= 0 N*s/m"},
    {"mu", nullptr, &ContactParams::mu, kEveryLaw, FieldCheck::non_negative, FieldCombine::min,
     "a friction coefficient >= 0"},
    {"E", "Pa", &ContactParams::E, law_bit(ContactLaw::hertz), FieldCheck::positive, FieldCombine::harmonic,
     "an effective modulus E* > 0 Pa"},
    {"en", nullptr, &ContactParams::en, law_bit(ContactLaw::hertz), FieldCheck::unit_interval, FieldCombine::mean,
     "a restitution coefficient in (0, 1]"},
};

inline bool field_value_ok(const ContactField& f, double v) {
  switch (f.check) {
    case FieldCheck::positive: return std::isfinite(v) && v > 0;
    case FieldCheck::non_negative: return std::isfinite(v) && v >= 0;
    case FieldCheck::unit_interval: return v > 0 && v <= 1;
  }
  return false;
}

inline double combine_field(const ContactField& f, double a, double b) {
  switch (f.combine) {
    case FieldCombine::series: return a + b > 0 ? a * b / (a + b) : 0.0;
    case FieldCombine::mean: return 0.5 * (a + b);
    case FieldCombine::min: return a < b ? a : b;
    case FieldCombine::harmonic: return a + b > 0 ? 2 * a * b / (a + b) : 0.0;
  }
  return 0;
}

}  // namespace pilebed
