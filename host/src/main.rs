//! The `tessera` binary: see `tessera --help`.

fn main() {
    std::process::exit(tessera::cli::run(std::env::args_os()));
}
