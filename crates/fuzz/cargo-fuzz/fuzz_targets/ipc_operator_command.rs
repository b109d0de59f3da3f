#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| hmmarl_fuzz::targets::check("ipc_operator_command", data));
