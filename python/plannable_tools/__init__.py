"""plannable's Python tools that run beside the Rust binary (weight conversion, reference benchmarks)."""
