//! A material upload: the document read, checked and turned into its row,
//! and its master curve drawn as the routes do.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    wetgrip_service::catalog::fuzz_material(data);
});
