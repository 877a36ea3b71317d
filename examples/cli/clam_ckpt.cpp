// clam-ckpt: inspect and convert weight files (docs/weights.md).
//   clam-ckpt info FILE                                 metadata (configs), tensors, dtypes, shapes
//   clam-ckpt export-safetensors IN.ckpt OUT.safetensors  PyTorch state_dict names and layout
//   clam-ckpt import-safetensors IN.safetensors OUT.ckpt  the inverse (also for PyTorch-written files)
// FILE may be a clam checkpoint or a safetensors file (told apart by clam's magic bytes).
#include <clam/control/runtime_policy.hpp>
#include <clam/io/safetensors.hpp>
#include <clam/io/torch_layout.hpp>
#include <clam/models/mlp_variant.hpp>

#include <CLI/CLI.hpp>

#include <cstdio>
#include <cstring>
#include <fstream>
#include <iterator>
#include <map>
#include <string>
#include <vector>

using namespace clam;

namespace {

struct Row {
  std::string name, dtype, shape;
  std::uint64_t numel, bytes;
};

std::vector<unsigned char> read_all(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw CheckpointError(path + ": cannot open");
  return std::vector<unsigned char>((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
}
bool is_clam_checkpoint(const std::vector<unsigned char>& b) {
  return b.size() >= 8 && std::memcmp(b.data(), Checkpoint::kMagic, 8) == 0;
}

void print_table(const std::string& path, const std::string& format, const std::map<std::string, std::string>& meta,
                 const std::vector<Row>& rows) {
  std::uint64_t values = 0, bytes = 0;
  std::size_t width = 4;
  for (const auto& r : rows) {
    values += r.numel;
    bytes += r.bytes;
    width = std::max(width, r.name.size());
  }
  std::printf("%s: %s\n", path.c_str(), format.c_str());
  std::printf("metadata (%zu entries):\n", meta.size());
  for (const auto& [k, v] : meta) std::printf("  %s = %s\n", k.c_str(), v.c_str());
  std::printf("tensors (%zu, %llu values, %llu bytes):\n", rows.size(), (unsigned long long)values, (unsigned long long)bytes);
  for (const auto& r : rows) std::printf("  %-*s  %-8s %s\n", int(width), r.name.c_str(), r.dtype.c_str(), r.shape.c_str());
}

void info(const std::string& path) {
  const auto bytes = read_all(path);
  std::vector<Row> rows;
  if (is_clam_checkpoint(bytes)) {
    const Checkpoint ck = Checkpoint::parse(bytes, path);
    for (const auto& [name, r] : ck.tensors())
      rows.push_back({name, dtype_name(r.dtype), Checkpoint::shape_str(r.shape), r.numel(), r.bytes.size()});
    print_table(path, "clam checkpoint (format " + std::to_string(Checkpoint::kFormatVersion) + ", column-major matrices)", ck.meta(), rows);
  } else {
    SafeTensorsFile st;
    try {
      st = SafeTensorsFile::parse(bytes, path);
    } catch (const CheckpointError& e) {
      throw CheckpointError(std::string(e.what()) + " (and it is not a clam checkpoint: no CLAMCKPT magic)");
    }
    for (const auto& [name, t] : st.tensors())
      rows.push_back({name, t.dtype, SafeTensorsFile::shape_str(t.shape), t.bytes.size() / safetensors_dtype_size(t.dtype), t.bytes.size()});
    print_table(path, "safetensors (C order, PyTorch layout)", st.metadata(), rows);
  }
}

void export_safetensors(const std::string& in, const std::string& out) {
  const auto bytes = read_all(in);
  if (!is_clam_checkpoint(bytes)) throw CheckpointError(in + ": not a clam checkpoint (export-safetensors reads clam's .ckpt files)");
  const SafeTensorsFile st = to_safetensors(Checkpoint::parse(bytes, in));
  st.write(out);
  std::printf("wrote %s: %zu tensors, %zu metadata entries (PyTorch layout)\n", out.c_str(), st.tensors().size(), st.metadata().size());
}

// A run-time policy of MLPs (what clam-train and the PyTorch converter write) must load as one;
// other checkpoints are written as they are.
std::string check_runtime_policy(const Checkpoint& ck, const std::string& path) {
  auto meta = [&](const std::string& k) { return ck.has_meta(k) ? ck.meta(k) : std::string(); };
  if (meta("kind") != RuntimePolicy<MlpNet<float>>::kKind) return "not a run-time policy: written without a load check";
  const bool mlp = meta("policy.config.type") == "mlp/leaky_relu" && (meta("has_decoder") != "1" || meta("decoder.config.type") == "mlp/leaky_relu");
  if (!mlp) return "a run-time policy of other network types: written without a load check";
  if (meta("has_decoder") == "1") {
    const auto p = RuntimePolicy<MlpNet<float>, MlpNet<float>>::load(path);
    return "loads as RuntimePolicy<MlpNet, MlpNet> (obs " + std::to_string(p.obs_dim()) + " -> act " + std::to_string(p.act_dim()) + ")";
  }
  const auto p = RuntimePolicy<MlpNet<float>>::load(path);
  return "loads as RuntimePolicy<MlpNet> (obs " + std::to_string(p.obs_dim()) + " -> act " + std::to_string(p.act_dim()) + ")";
}

void import_safetensors(const std::string& in, const std::string& out) {
  const auto bytes = read_all(in);
  if (is_clam_checkpoint(bytes)) throw CheckpointError(in + ": already a clam checkpoint (import-safetensors reads .safetensors files)");
  const Checkpoint ck = checkpoint_from_safetensors(SafeTensorsFile::parse(bytes, in));
  // Checked under a temporary name, so a failed check leaves an existing OUT as it was.
  const std::string unchecked = out + ".unchecked";
  ck.write(unchecked);
  std::string checked;
  try {
    checked = check_runtime_policy(ck, unchecked);
  } catch (const Error& e) {
    std::remove(unchecked.c_str());
    throw CheckpointError(in + ": imported, but the result is not a usable run-time policy (" + e.what() + "); nothing written");
  }
  if (std::rename(unchecked.c_str(), out.c_str()) != 0) throw CheckpointError(out + ": cannot rename " + unchecked + " into place");
  std::printf("wrote %s: %zu tensors, %zu metadata entries; %s\n", out.c_str(), ck.tensors().size(), ck.meta().size(), checked.c_str());
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"clam-ckpt: inspect clam checkpoints and convert them to and from safetensors (PyTorch state_dict names; docs/weights.md)"};
  app.require_subcommand(1);
  std::string file, in, out;
  auto* cmd_info = app.add_subcommand("info", "print a checkpoint's or safetensors file's metadata (configs) and tensors");
  cmd_info->add_option("FILE", file, "a clam .ckpt or a .safetensors file")->required();
  auto* cmd_export = app.add_subcommand("export-safetensors", "clam checkpoint -> safetensors in PyTorch's layout");
  cmd_export->add_option("IN", in, "clam checkpoint")->required();
  cmd_export->add_option("OUT", out, "safetensors file to write")->required();
  auto* cmd_import = app.add_subcommand("import-safetensors", "safetensors -> clam checkpoint (checks that a run-time policy loads)");
  cmd_import->add_option("IN", in, "safetensors file")->required();
  cmd_import->add_option("OUT", out, "clam checkpoint to write")->required();
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);
    return code == 0 ? 0 : 2;
  }
  try {
    if (*cmd_info) info(file);
    if (*cmd_export) export_safetensors(in, out);
    if (*cmd_import) import_safetensors(in, out);
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "clam-ckpt: error: %s\n", e.what());
    return 1;
  }
}
