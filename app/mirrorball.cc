// The `mirrorball` command-line tool: one binary, thin subcommands over the
// libraries. Exit statuses are listed in core/error.h and docs/commands/README.md.

#include <iostream>
#include <string>

#include <CLI/CLI.hpp>

#include "app/commands.h"
#include "app/common_options.h"
#include "core/error.h"
#include "core/file_util.h"
#include "mb/version.h"

int main(int argc, char** argv) {
  // Ctrl-C (and SIGTERM, SIGHUP) removes the temporaries of unfinished outputs.
  mb::InstallInterruptCleanup();
  CLI::App app{
      "mirrorball: calibrated HDR environment maps from photographs of a mirror ball.\n"
      "Fits the ball at its real (finite) distance and resamples into lat-long, cube,\n"
      "angular and sphere maps.",
      "mirrorball"};
  app.set_version_flag("--version", std::string("mirrorball ") + mb::kVersion);
  app.require_subcommand(1);
  app.fallthrough(false);
  mb::app::AddUnwrapCommand(app);
  mb::app::AddMergeCommand(app);
  mb::app::AddCalibrateCommand(app);
  mb::app::AddDetectCommand(app);
  mb::app::AddRenderCommand(app);
  mb::app::AddValidateCommand(app);
  mb::app::AddConvertCommand(app);
  mb::app::AddBatchCommand(app);
  mb::app::RefuseEmptyAndNonFiniteValues(&app);

  // A first word that is neither a flag nor a command is a typo: say so
  // (CLI11 would only say that a command is required).
  if (argc > 1 && argv[1][0] != '-') {
    bool known = false;
    for (const CLI::App* sub : app.get_subcommands({})) known |= sub->get_name() == argv[1];
    if (!known) {
      std::cerr << "mirrorball: unknown command '" << argv[1] << "'\n"
                << "Run 'mirrorball --help' for the list of commands.\n";
      return mb::kExitUsage;
    }
  }
  // All or nothing: a command's outputs appear only when it succeeds
  // (core/file_util.h); its inputs are protected from being overwritten.
  mb::OutputTransaction outputs;
  auto discarded = [&outputs]() {
    const size_t n = outputs.staged().size();
    if (n > 0)
      std::cerr << "mirrorball: nothing was written (" << n << " finished outputs discarded)\n";
  };
  try {
    app.parse(argc, argv);
    if (mb::app::RunParsedAction(app)) outputs.Commit();
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);  // help goes to stdout, status 0
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    std::cerr << "mirrorball: " << e.what() << "\n"
              << "Run 'mirrorball --help' for the list of commands and "
                 "'mirrorball COMMAND --help' for a command's options.\n";
    return mb::kExitUsage;
  } catch (const mb::Error& e) {
    std::cerr << "mirrorball: error: " << e.what() << "\n";
    discarded();
    return e.exit_status();
  } catch (const std::exception& e) {
    std::cerr << "mirrorball: error: " << e.what() << "\n";
    discarded();
    return mb::kExitFailure;
  }
  return mb::kExitOk;
}
