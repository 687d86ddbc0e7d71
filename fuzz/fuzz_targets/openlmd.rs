//! What an IRC5 (or anything on its ports) sends: command-server replies, logger frames in
//! both formats fed in pieces, job files, and the command lines the emulator parses.
#![no_main]
use layerguard_abb::{LoggerDecoder, LoggerFormat, MessageParser, Request, parse_job, parse_reply};

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    for request in [Request::Ping, Request::GetCartesian, Request::GetJoints] {
        let _ = parse_reply(&request, data);
    }
    for format in [LoggerFormat::Raw, LoggerFormat::Text] {
        let mut decoder = LoggerDecoder::new(format);
        for piece in data.chunks(7) {
            decoder.push(piece);
            while decoder.next_decoded().is_some() {}
        }
    }
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = parse_job(text);
    }
    let mut parser = MessageParser::default();
    let _ = parser.parse(data);
});
