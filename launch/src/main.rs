//! `bodyguard`: the user-facing command line. Thin by design: parsing and printing here, the
//! work in the libraries.

mod cli;
mod table;
mod train;

use clap::Parser;

fn main() {
    let args = cli::Cli::parse();
    if let Err(e) = cli::run(args) {
        eprintln!("error: {e:#}");
        std::process::exit(2);
    }
}
