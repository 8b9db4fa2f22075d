//! The paper's Tables 1 to 4: `cargo bench --bench paper -- --scale small --out target/paper`.
fn main() {}
