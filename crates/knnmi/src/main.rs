//! The `knnmi` command: KSG mutual information and feature selection on tables.

// An allocator that keeps freed pages: glibc returns them to the system and faults them
// in again on the next estimate.
#[cfg(feature = "mimalloc")]
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    std::process::exit(knnmi::cli::run(std::env::args_os()))
}
