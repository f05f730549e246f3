#pragma once
// Subcommands of the `mirrorball` binary. Each Add*Command registers a CLI11
// subcommand whose callback parses flags into the library's options struct
// and calls one library function (CONVENTIONS.md: library first, thin CLI).
// Callbacks report bad input by throwing mb::InputError; main() prints it
// and exits with its status.

#include <CLI/CLI.hpp>

namespace mb::app {

void AddConvertCommand(CLI::App& app);

}  // namespace mb::app
