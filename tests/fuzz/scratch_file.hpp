// The loaders that read a file (configuration, sequence) are fuzzed through a file: one scratch
// folder per process, written anew for every input.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <string>

namespace sta::fuzz {

// The scratch folder of this process (created on first use, with `icd` linked to the shipped
// ICD and an empty `dds.xml`, so that configuration inputs may name them relatively).
const std::filesystem::path& scratch_dir();
// Writes the input to scratch_dir()/name and returns the path.
std::filesystem::path write_scratch(const std::string& name, const uint8_t* data, size_t size);

}  // namespace sta::fuzz
