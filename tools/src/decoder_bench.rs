//! `dlepvt bench --decoders`: the throughput of the stream engine's UBX and RTCM 3 frame
//! decoders (framing and checksums) on clean replayed streams and on adversarial bytes.

use host_gnss::scenario::load_scenario;
use shared_model::engine::stream::{BASE_BUFFER, ROVER_BUFFER};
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

/// Prints the decoding rates of the stream engine's two frame decoders (best of `repeat`) on the
/// streams `dlepvt replay` makes of `manifest` (clean) and on adversarial bytes.
pub fn run(manifest: Option<&Path>, repeat: usize) -> anyhow::Result<()> {
    let manifest = manifest.ok_or_else(|| anyhow::anyhow!("--decoders needs a scenario manifest (its replayed streams are the clean input)"))?;
    let scenario = load_scenario(manifest)?;
    let streams = host_gnss::replay::replay(&scenario, false, shared_model::wire::rtcm::MsmKind::MSM7)?;
    // One MiB of each: the clean streams repeated, or an adversarial pattern repeated.
    let fill = |pattern: &[u8]| pattern.iter().copied().cycle().take(1 << 20).collect::<Vec<u8>>();
    // RTCM 3: preamble, a 1023-byte length (reserved bits zero), repeated every 3 bytes.
    let rtcm_attack = fill(&[0xD3, 0x03, 0xFF]);
    // UBX: sync, class and id 0, the longest payload length decoded, every 6 bytes.
    let longest = shared_model::wire::ubx::FrameDecoder::<ROVER_BUFFER>::MAX_FRAME;
    let ubx_length = (longest - 8) as u16;
    let ubx_attack = fill(&[0xB5, 0x62, 0, 0, ubx_length.to_le_bytes()[0], ubx_length.to_le_bytes()[1]]);
    println!("| decoder input (1 MiB) | frames | MB/s |");
    println!("|---|---:|---:|");
    let rows = [
        ("UBX, replayed rover stream", decode_rate::<Ubx, ROVER_BUFFER>(&fill(&streams.rover), repeat)),
        ("UBX, adversarial (sync + the longest length every 6 bytes)", decode_rate::<Ubx, ROVER_BUFFER>(&ubx_attack, repeat)),
        ("RTCM 3, replayed base stream (MSM7)", decode_rate::<Rtcm3, BASE_BUFFER>(&fill(&streams.base), repeat)),
        ("RTCM 3, adversarial (D3 03 FF repeated)", decode_rate::<Rtcm3, BASE_BUFFER>(&rtcm_attack, repeat)),
    ];
    for (name, (frames, rate)) in rows {
        println!("| {name} | {frames} | {rate:.2} |");
    }
    Ok(())
}
