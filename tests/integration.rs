//! The integration tests, compiled as one binary (each test file a module of it), so that the
//! crate and proptest are linked into one test executable rather than one per file. A test of
//! one file runs with its module path as the filter, e.g.
//! `cargo test --release --test integration fuzz_scenario::`.
//! `tests/alloc_count.rs` stays a binary of its own: it installs a counting global allocator.

mod common;

mod absorbers;
mod crush;
mod fuzz_scenario;
mod proptest_physics;
mod snapshot_limits;
mod vehicles_contact;
