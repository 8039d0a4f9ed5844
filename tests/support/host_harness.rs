// The biaxial host's modules and test helpers (biaxial::testing), for the tests that still
// `include!` this file (tests/host_freefem.rs); the others `use biaxial::testing::*;` directly.
use biaxial::testing::*;
