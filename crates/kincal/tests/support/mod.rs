//! Code shared by the integration tests (`mod support;` in each test file). Each test binary
//! uses part of it.
#![allow(dead_code)]

pub mod urdf_fk;
