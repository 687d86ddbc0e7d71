//! A Zenoh payload of any bytes, decoded as each message of the bus (the first byte picks
//! which): an error or a message, never a panic.
#![no_main]
use layerguard_wire::decode;
use layerguard_wire::msg::{
    Alert, CloudChunk, CommandReply, DefectReport, Profile, RobotCommand, RobotState,
    SegmentedWindow,
};

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Some((&which, rest)) = data.split_first() else {
        return;
    };
    match which % 8 {
        0 => drop(decode::<RobotState>(rest)),
        1 => drop(decode::<RobotCommand>(rest)),
        2 => drop(decode::<CommandReply>(rest)),
        3 => drop(decode::<Profile>(rest)),
        4 => drop(decode::<CloudChunk>(rest)),
        5 => drop(decode::<SegmentedWindow>(rest)),
        6 => drop(decode::<DefectReport>(rest)),
        _ => drop(decode::<Alert>(rest)),
    }
});
