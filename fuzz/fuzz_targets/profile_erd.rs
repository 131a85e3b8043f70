//! The erd reader through the whole preparation of an upload
//! (`catalog::ingest_profile`: read, check, analyse, crop, prepare, spectrum).
#![no_main]
use libfuzzer_sys::fuzz_target;
use wetgrip_core::Format;

fuzz_target!(|data: &[u8]| {
    wetgrip_service::catalog::fuzz_ingest(Format::Erd, data);
});
