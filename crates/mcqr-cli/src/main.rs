//! `mcqr-cli`: collect | meta-train | eval | reproduce.

fn main() {
    println!("mcqr-cli {}", env!("CARGO_PKG_VERSION"));
}
