#pragma once
// The example tools' command-line front end (clam-train, clam-annotate, clam-make-synthetic,
// clam-experiment; the WidowX tools can use it too): options declared with CLI11, every option
// also accepted from `--config FILE` ("key = value" lines, # comments; the command line wins;
// an option given twice takes the last value),
// and one error policy for all tools:
//   usage errors: an unknown option or config key, a value that does not parse or is out of
//   range, a missing required option, or a tools::UsageError from the tool itself
//       -> "TOOL: <message>" and a pointer to --help on stderr, exit status 2;
//   any other exception -> "TOOL: error: <message>" on stderr, exit status 1.
//
//   int main(int argc, char** argv) {
//     clam::tools::Tool tool("clam-x", "What it does.");
//     int n = 3;
//     tool.app().add_option("--n", n, "how many")->check(clam::tools::in_range(1, 10));
//     return tool.run(argc, argv, [&] { ...; return 0; });
//   }
#include <CLI/CLI.hpp>

#include <charconv>
#include <cstdio>
#include <functional>
#include <stdexcept>
#include <string>
#include <type_traits>

namespace clam::tools {

// A usage error the tool finds itself (an option combination CLI11 cannot check).
struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// The shortest text that reads back as v: 1e-08, 0.0003, 1024 (not std::to_string's 0.000000).
template <class T>
std::string readable(T v) {
  if constexpr (std::is_integral_v<T>) {
    return std::to_string(v);
  } else {
    char buf[32];
    const auto r = std::to_chars(buf, buf + sizeof buf, static_cast<double>(v));
    return std::string(buf, r.ptr);
  }
}

// Checks that an option's value parses as T and lies in [lo, hi] (NaN never does).
template <class T>
CLI::Validator in_range(T lo, T hi) {
  const std::string range = "[" + readable(lo) + ", " + readable(hi) + "]";
  return CLI::Validator(
      [lo, hi, range](std::string& in) -> std::string {
        T v{};
        if (!CLI::detail::lexical_cast(in, v)) return "'" + in + "' is not " + (std::is_integral_v<T> ? "an integer" : "a number");
        if (!(v >= lo && v <= hi)) return in + " is outside " + range;
        return {};
      },
      "in " + range);
}

class Tool {
 public:
  Tool(std::string name, const std::string& description) : name_(std::move(name)), app_(description, name_) {
    app_.set_config("--config", "", "read options from FILE: 'key = value' lines, # comments (the command line wins)");
    app_.allow_config_extras(CLI::config_extras_mode::error);
    app_.option_defaults()->always_capture_default()->multi_option_policy(CLI::MultiOptionPolicy::TakeLast);  // the last one wins
    app_.get_formatter()->column_width(34);
  }
  CLI::App& app() { return app_; }
  const std::string& name() const { return name_; }

  // Parses the command line (and --config), then runs `body`; returns the exit status.
  int run(int argc, char** argv, const std::function<int()>& body) {
    try {
      app_.parse(argc, argv);
    } catch (const CLI::ParseError& e) {
      if (e.get_exit_code() == static_cast<int>(CLI::ExitCodes::Success)) return app_.exit(e);  // --help
      return usage_error(message(e));
    }
    try {
      return body();
    } catch (const UsageError& e) {
      return usage_error(e.what());
    } catch (const std::exception& e) {
      std::fprintf(stderr, "%s: error: %s\n", name_.c_str(), e.what());
      return 1;
    }
  }

 private:
  int usage_error(const std::string& msg) const {
    std::fprintf(stderr, "%s: %s\nRun '%s --help' for the options.\n", name_.c_str(), msg.c_str(), name_.c_str());
    return 2;
  }
  // CLI11's wording for a config key it does not know names the key but not the problem.
  static std::string message(const CLI::ParseError& e) {
    const std::string m = e.what(), prefix = "INI was not able to parse ";
    if (m.rfind(prefix, 0) == 0) return "unknown option '" + m.substr(prefix.size()) + "' in the --config file";
    return m;
  }

  std::string name_;
  CLI::App app_;
};

}  // namespace clam::tools
