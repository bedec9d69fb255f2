#pragma once
// A seeded mutation fuzzer for text parsers (a portable stand-in for libFuzzer, which needs clang): each case is a
// corpus file changed by 1-4 random edits (a byte replaced, a token that parsers trip on inserted, a range deleted,
// a line duplicated, the text cut short). A parser passes when every case either parses or throws tagvio's
// InputError / ConfigError; any other exception (or, under the sanitizers, any memory error) is a failure.
#include <cstdint>
#include <random>
#include <string>
#include <vector>

namespace tagvio::test {

class Mutator {
 public:
  explicit Mutator(uint64_t seed) : rng_(seed) {}

  std::string mutate(const std::string& in) {
    std::string s = in;
    const int edits = 1 + static_cast<int>(pick(4));
    for (int e = 0; e < edits; ++e) {
      switch (pick(5)) {
        case 0:  // one byte replaced by any byte
          if (!s.empty()) s[pick(s.size())] = static_cast<char>(pick(256));
          break;
        case 1: {  // a token parsers trip on
          static const std::vector<std::string> tokens = {
              ",", "\n", ":", "[", "]", "{", "}", "'", "\"", "- ", "  ", "\t", "\r", "#", "&a", "*a", "!!binary",
              "nan", "-nan", "inf", "-1", "0", "1e999", "-1e999", "1e-400", "99999999999999999999999",
              "-9223372036854775809", "0x10", ".5", "5.", "1,2", "\xff\xfe", std::string(1, '\0'), "~", "null"};
          s.insert(s.empty() ? 0 : pick(s.size() + 1), tokens[pick(tokens.size())]);
          break;
        }
        case 2:  // a range deleted
          if (!s.empty()) {
            const size_t a = pick(s.size());
            s.erase(a, 1 + pick(std::min<size_t>(40, s.size() - a)));
          }
          break;
        case 3: {  // a line duplicated
          if (s.empty()) break;
          const size_t a = s.rfind('\n', pick(s.size()));
          const size_t b0 = a == std::string::npos ? 0 : a + 1;
          const size_t b1 = s.find('\n', b0);
          const std::string line = s.substr(b0, b1 == std::string::npos ? std::string::npos : b1 - b0 + 1);
          s.insert(b0, line);
          break;
        }
        default:  // cut short
          s.resize(pick(s.size() + 1));
      }
    }
    return s;
  }

 private:
  size_t pick(size_t n) { return n == 0 ? 0 : static_cast<size_t>(rng_() % n); }
  std::mt19937_64 rng_;
};

}  // namespace tagvio::test
