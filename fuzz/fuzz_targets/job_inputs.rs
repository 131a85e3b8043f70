//! An execution request's inputs: split, deserialized, validated against
//! the example profile and the built-in material, estimated and checked
//! against the default limits, as submission does.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    wetgrip_service::catalog::fuzz_inputs(data);
});
