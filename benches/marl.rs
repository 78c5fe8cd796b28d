//! MARL benchmarks (filled in below).
fn main() {}
