#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| hmmarl_fuzz::targets::check("host_link_replies", data));
