#pragma once
// Checks for programming errors (the first of the three error tiers in
// docs/development.md): a failed check is a bug, so it prints both operands and
// aborts. Bad input is reported with mb::InputError (core/error.h) instead.

#include <cstdlib>
#include <iostream>
#include <sstream>

namespace mb::internal {

[[noreturn]] inline void CheckFailed(const char* file, int line, const std::string& what) {
  std::cerr << "mirrorball: internal check failed at " << file << ":" << line << ": " << what
            << "\n(this is a bug; please report it with the command line that caused it)\n";
  std::abort();
}

template <typename A, typename B>
std::string DescribeBinary(const char* expr_a, const char* op, const char* expr_b, const A& a,
                           const B& b) {
  std::ostringstream os;
  os.precision(17);
  os << expr_a << " " << op << " " << expr_b << " (" << a << " vs " << b << ")";
  return os.str();
}

}  // namespace mb::internal

#define MB_CHECK(cond)                                                                   \
  do {                                                                                   \
    if (!(cond)) ::mb::internal::CheckFailed(__FILE__, __LINE__, "MB_CHECK(" #cond ")"); \
  } while (0)

#define MB_CHECK_OP_(op, a, b)                                                    \
  do {                                                                            \
    const auto& mb_check_a_ = (a);                                                \
    const auto& mb_check_b_ = (b);                                                \
    if (!(mb_check_a_ op mb_check_b_))                                            \
      ::mb::internal::CheckFailed(                                                \
          __FILE__, __LINE__,                                                     \
          ::mb::internal::DescribeBinary(#a, #op, #b, mb_check_a_, mb_check_b_)); \
  } while (0)

#define MB_CHECK_EQ(a, b) MB_CHECK_OP_(==, a, b)
#define MB_CHECK_NE(a, b) MB_CHECK_OP_(!=, a, b)
#define MB_CHECK_LT(a, b) MB_CHECK_OP_(<, a, b)
#define MB_CHECK_LE(a, b) MB_CHECK_OP_(<=, a, b)
#define MB_CHECK_GT(a, b) MB_CHECK_OP_(>, a, b)
#define MB_CHECK_GE(a, b) MB_CHECK_OP_(>=, a, b)
