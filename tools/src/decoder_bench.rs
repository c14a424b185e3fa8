//! `dlepvt bench --decoders`: the throughput of the stream engine's UBX and RTCM 3 frame
//! decoders (framing and checksums) on clean replayed streams and on adversarial bytes.

use anyhow::Context;
use host_gnss::scenario::load_scenario;
use shared_model::engine::stream::{RoverDecoder, BASE_BUFFER, ROVER_BUFFER};
use shared_model::wire::framing::{FrameDecoder, Protocol};
use shared_model::wire::{rtcm::Rtcm3, ubx::Ubx};
use std::path::Path;
use std::time::Instant;

/// Frames found in `bytes` by a fresh `FrameDecoder<P, N>` fed 256-byte chunks (the stream
/// engine's reads), and the best decoding rate of `repeat` passes in MB/s.
fn decode_rate<P: Protocol, const N: usize>(bytes: &[u8], repeat: usize) -> (u32, f64) {
    let mut best = (0, 0.0_f64);
    for _ in 0..repeat.max(1) {
        let mut decoder = FrameDecoder::<P, N>::new();
        let t0 = Instant::now();
        for chunk in bytes.chunks(256) {
            let mut rest = chunk;
            while !rest.is_empty() {
                rest = &rest[decoder.push(rest)..];
                while decoder.next_frame().is_some() {}
            }
        }
        decoder.finish();
        while decoder.next_frame().is_some() {}
        let rate = bytes.len() as f64 / 1e6 / t0.elapsed().as_secs_f64();
        best = (decoder.stats().frames, best.1.max(rate));
    }
    best
}

/// The adversarial inputs, one MiB each: (name, file name, bytes). Every pattern is a run of
/// frame starts none of which verifies, each announcing a long frame (most the longest the
/// pattern allows), so that each one waits for its far end and costs a checksum check there.
pub fn adversarial_inputs() -> [(&'static str, &'static str, Vec<u8>); 5] {
    let fill = |pattern: &[u8]| pattern.iter().copied().cycle().take(1 << 20).collect::<Vec<u8>>();
    let longest = RoverDecoder::MAX_FRAME;
    let le = |total: usize| ((total - 8) as u16).to_le_bytes();
    let ubx_plain = le(longest);
    [
        ("UBX, adversarial (sync + the longest length every 6 bytes)", "ubx-every-6.ubx", fill(&[0xB5, 0x62, 0, 0, ubx_plain[0], ubx_plain[1]])),
        // The densest: `B5 62 0F` repeated, a frame start every 3 bytes (class 0x0F, id 0xB5,
        // announcing 0x0F62 payload bytes: each start's length is the next one's sync).
        ("UBX, adversarial worst case (B5 62 0F repeated: a frame start every 3 bytes)", "ubx-densest.ubx", fill(&[0xB5, 0x62, 0x0F])),
        // As dense with the class byte (the next start's length high byte) stepping through
        // 0..16, so that the announced lengths (98 to 3 938 bytes) and far ends scatter.
        (
            "UBX, adversarial (B5 62 and a class stepping through 0-15: lengths scattered)",
            "ubx-scattered.ubx",
            (0..1 << 20).map(|k| [0xB5, 0x62, (7 * (k / 3) % 16) as u8][k % 3]).collect(),
        ),
        // RTCM 3: preamble, a 1023-byte length (reserved bits zero), repeated every 3 bytes.
        ("RTCM 3, adversarial (D3 03 FF repeated)", "rtcm-every-3.rtcm", fill(&[0xD3, 0x03, 0xFF])),
        // The densest: `D3 03` repeated, a frame start every 2 bytes announcing 0x3D3 bytes.
        ("RTCM 3, adversarial worst case (D3 03 repeated: a frame start every 2 bytes)", "rtcm-densest.rtcm", fill(&[0xD3, 0x03])),
    ]
}

/// Writes [`adversarial_inputs`] into `dir` (for the firmware's count of instructions per byte,
/// `bench/decoder_instructions.sh`).
pub fn write_adversarial_inputs(dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create the directory", dir.display()))?;
    for (_, file, bytes) in adversarial_inputs() {
        let path = dir.join(file);
        std::fs::write(&path, bytes).with_context(|| format!("{}: cannot write", path.display()))?;
    }
    Ok(())
}

/// Prints the decoding rates of the stream engine's two frame decoders (best of `repeat`) on the
/// streams `dlepvt replay` makes of `manifest` (clean) and on adversarial bytes.
pub fn run(manifest: Option<&Path>, repeat: usize) -> anyhow::Result<()> {
    let manifest = manifest.ok_or_else(|| anyhow::anyhow!("--decoders needs a scenario manifest (its replayed streams are the clean input)"))?;
    let scenario = load_scenario(manifest)?;
    let streams = host_gnss::replay::replay(&scenario, false, shared_model::wire::rtcm::MsmKind::MSM7)?;
    // One MiB of each clean stream, repeated.
    let fill = |stream: &[u8]| stream.iter().copied().cycle().take(1 << 20).collect::<Vec<u8>>();
    println!("| decoder input (1 MiB) | frames | MB/s | of clean |");
    println!("|---|---:|---:|---:|");
    let clean_ubx = decode_rate::<Ubx, ROVER_BUFFER>(&fill(&streams.rover), repeat);
    let clean_rtcm = decode_rate::<Rtcm3, BASE_BUFFER>(&fill(&streams.base), repeat);
    println!("| UBX, replayed rover stream | {} | {:.2} | |", clean_ubx.0, clean_ubx.1);
    println!("| RTCM 3, replayed base stream (MSM7) | {} | {:.2} | |", clean_rtcm.0, clean_rtcm.1);
    for (name, file, bytes) in adversarial_inputs() {
        let ((frames, rate), clean) = if file.ends_with(".ubx") {
            (decode_rate::<Ubx, ROVER_BUFFER>(&bytes, repeat), clean_ubx.1)
        } else {
            (decode_rate::<Rtcm3, BASE_BUFFER>(&bytes, repeat), clean_rtcm.1)
        };
        println!("| {name} | {frames} | {rate:.2} | {:.1} % |", 100.0 * rate / clean);
    }
    Ok(())
}
