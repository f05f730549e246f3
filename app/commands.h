#pragma once
// Subcommands of the `mirrorball` binary. Each Add*Command registers a CLI11
// subcommand and its action with SetAction. The action parses the flags into
// the library's options struct and calls one library function (docs/development.md:
// library first, thin CLI). main() runs the chosen command's action only after
// the whole command line has parsed cleanly, so a mistyped flag never leaves a
// half-done job. Actions report bad input by throwing mb::InputError; main()
// prints it and exits with its status.

#include <functional>

#include <CLI/CLI.hpp>

namespace mb::app {

void SetAction(CLI::App* command, std::function<void()> action);
// Runs the action of the subcommand that was parsed; false if there is none.
bool RunParsedAction(const CLI::App& app);

void AddConvertCommand(CLI::App& app);
void AddUnwrapCommand(CLI::App& app);
void AddCalibrateCommand(CLI::App& app);
void AddDetectCommand(CLI::App& app);
void AddRenderCommand(CLI::App& app);
void AddValidateCommand(CLI::App& app);
void AddBatchCommand(CLI::App& app);
void AddMergeCommand(CLI::App& app);

}  // namespace mb::app
