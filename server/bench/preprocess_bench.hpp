#pragma once

namespace sta {

// `sta-bench preprocess [--json] [--repeat N] [--no-reference]`
int preprocess_bench_main(int argc, char** argv);

}  // namespace sta
