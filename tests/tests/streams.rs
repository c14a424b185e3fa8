//! The byte streams of the co-processor: RTCM 3 and UBX encode/decode on real data, stream
//! replay of a real scenario through the `shared-model` stream engine (against the RINEX
//! pipeline), and faults (flipped bits, truncation, garbage) survived without panics.

use host_gnss::replay::replay;
use host_gnss::scenario::load_scenario;
use shared_model::engine::stream::StreamSummary;
use shared_model::gnss::clock_jump::MILLISECOND_RANGE;
use shared_model::gnss::ephemeris::{Ephemeris, KeplerEphemeris};
use shared_model::gnss::observables::ObsEpoch;
use shared_model::gnss::satellite::{Constellation, SatId};
use shared_model::wire::rtcm::{decode, encode_ephemeris, encode_observations, msm, BaseMessage, MsmKind, MAX_FRAME};
use shared_model::wire::ubx::{self, Frame};
use shared_model::wire::EncodeError;
use system_tests::{host_stream_run, result_frames as results, shipped_manifest};

fn frames(bytes: &[u8]) -> Vec<Vec<u8>> {
    let mut d = shared_model::engine::stream::BaseDecoder::new();
    let mut out = Vec::new();
    let mut rest = bytes;
    while !rest.is_empty() {
        let n = d.push(rest);
        rest = &rest[n..];
        while let Some(f) = d.next_frame() {
            out.push(f.to_vec());
        }
    }
    out
}

#[test]
fn ephemerides_and_observations_survive_rtcm() {
    let s = load_scenario(&shipped_manifest("matrtklib_static_nagoya")).unwrap();
    let mut buf = vec![0u8; 8 * MAX_FRAME];
    let mut checked = [0usize; 4];
    for e in &s.nav.ephemerides {
        let Ok(n) = encode_ephemeris(e, &mut buf) else { continue };
        let f = &frames(&buf[..n])[0];
        let t = e.toe().add_seconds(300.0);
        let BaseMessage::Ephemeris(back) = decode(f, e.toe().add_seconds(3600.0)).unwrap() else { panic!("not an ephemeris") };
        assert_eq!(back.sat(), e.sat());
        let (a, b) = (e.state_at(t).unwrap(), back.state_at(t).unwrap());
        let limit = if matches!(e, Ephemeris::Glonass(_)) { 2.0 } else { 0.05 };
        assert!((a.pos - b.pos).norm() < limit, "{:?}: {} m", e.sat(), (a.pos - b.pos).norm());
        assert!((a.clock_bias - b.clock_bias).abs() * 3e8 < 0.05);
        checked[e.sat().constellation.index()] += 1;
    }
    assert!(checked.iter().all(|&n| n > 0), "every constellation: {checked:?}");
    // The encoder says why it wrote nothing: a buffer one byte short, a message that cannot
    // carry the satellite.
    let Some(Ephemeris::Kepler(gps)) = s.nav.ephemerides.iter().find(|e| matches!(e, Ephemeris::Kepler(_))).copied() else { panic!("no Kepler ephemeris") };
    let n = encode_ephemeris(&Ephemeris::Kepler(gps), &mut buf).unwrap();
    assert_eq!(encode_ephemeris(&Ephemeris::Kepler(gps), &mut buf[..n - 1]), Err(EncodeError::BufferTooSmall));
    let as_glonass = Ephemeris::Kepler(KeplerEphemeris { sat: SatId::new(Constellation::Glonass, 1).unwrap(), ..gps });
    assert!(matches!(encode_ephemeris(&as_glonass, &mut buf), Err(EncodeError::Unrepresentable(_))));
    let base = s.base.as_ref().unwrap();
    let channel = |sat: shared_model::gnss::satellite::SatId| s.nav.ephemerides.iter().find(|e| e.sat() == sat).map_or(0, |e| e.glonass_channel());
    // Every MSM kind: code to the field resolution, Doppler where the kind carries it.
    for (k, code_step, cn0_step) in [(4, 2f64.powi(-24), 1.0), (5, 2f64.powi(-24), 1.0), (6, 2f64.powi(-29), 1.0 / 16.0), (7, 2f64.powi(-29), 1.0 / 16.0)] {
        let kind = MsmKind::new(k).unwrap();
        for epoch in base.obs.epochs.iter().take(20) {
            let n = encode_observations(epoch, kind, 1, &channel, &mut buf).unwrap();
            let mut back = Vec::new();
            for f in frames(&buf[..n]) {
                let BaseMessage::Observations(m) = decode(&f, epoch.time).unwrap() else { panic!() };
                assert_eq!(m.time, epoch.time);
                let mut e = ObsEpoch::EMPTY;
                msm::read_observations(&f, &m, &mut e).unwrap();
                back.extend(e.observations);
            }
            assert_eq!(back.len(), epoch.observations.len());
            for o in &epoch.observations {
                let b = back.iter().find(|b| b.sat == o.sat).unwrap();
                assert!((b.code - o.code).abs() <= 0.51 * code_step * 299_792.458, "MSM{k} {:?} code {} vs {}", o.sat, b.code, o.code);
                assert_eq!(b.doppler.is_some(), o.doppler.is_some() && k % 2 == 1, "MSM{k} {:?} Doppler", o.sat);
                if let (Some(x), Some(y)) = (o.doppler, b.doppler) {
                    assert!((x - y).abs() < 0.01, "{:?} doppler {x} vs {y}", o.sat);
                }
                assert!((o.cn0.unwrap() - b.cn0.unwrap()).abs() <= cn0_step / 2.0 + 1e-9);
            }
        }
    }
}

/// Our MSM4/MSM7 frames read by an independent decoder (rtcm-rs) give the same fields.
#[test]
fn msm_frames_read_back_by_rtcm_rs() {
    use rtcm_rs::{Message, MessageFrame};
    let s = load_scenario(&shipped_manifest("matrtklib_static_nagoya")).unwrap();
    let c = 299_792.458;
    let mut buf = vec![0u8; 8 * MAX_FRAME];
    let channel = |sat: shared_model::gnss::satellite::SatId| s.nav.ephemerides.iter().find(|e| e.sat() == sat).map_or(0, |e| e.glonass_channel());
    let mut checked = 0;
    for epoch in s.base.as_ref().unwrap().obs.epochs.iter().take(5) {
        for kind in [MsmKind::MSM4, MsmKind::MSM7] {
            let n = encode_observations(epoch, kind, 7, &channel, &mut buf).unwrap();
            for f in frames(&buf[..n]) {
                let BaseMessage::Observations(header) = decode(&f, epoch.time).unwrap() else { panic!() };
                let mut ours = ObsEpoch::EMPTY;
                msm::read_observations(&f, &header, &mut ours).unwrap();
                let find = |prn: u8| ours.observations.iter().find(|o| o.sat.prn == prn).unwrap();
                match MessageFrame::new(&f).unwrap().get_message() {
                    Message::Msg1077(m) => {
                        assert_eq!(u64::from(m.gps_epoch_time_ms), (epoch.time.tow() * 1000.0).round() as u64);
                        assert_eq!(m.reference_station_id, 7);
                        for sig in m.data_segment.signal_data.iter() {
                            let sat = m.data_segment.satellite_data.iter().find(|d| d.satellite_id == sig.satellite_id).unwrap();
                            let code = (f64::from(sat.gnss_satellite_rough_range_integer_ms.unwrap())
                                + sat.gnss_satellite_rough_range_mod1ms_ms
                                + sig.gnss_signal_fine_pseudorange_ext_ms.unwrap())
                                * c;
                            let o = find(sig.satellite_id);
                            assert!((code - o.code).abs() < 1e-6, "{code} vs {}", o.code);
                            assert_eq!(sig.gnss_signal_cnr_ext_dbhz, o.cn0);
                            let rate = f64::from(sat.gnss_satellite_rough_phaserange_rates_m_s.unwrap()) + sig.gnss_signal_fine_phaserange_rate_m_s.unwrap();
                            let doppler = -rate * 1575.42e6 / (c * 1000.0);
                            assert!((doppler - o.doppler.unwrap()).abs() < 1e-6);
                            checked += 1;
                        }
                    }
                    Message::Msg1074(m) => {
                        for sig in m.data_segment.signal_data.iter() {
                            let sat = m.data_segment.satellite_data.iter().find(|d| d.satellite_id == sig.satellite_id).unwrap();
                            let code = (f64::from(sat.gnss_satellite_rough_range_integer_ms.unwrap())
                                + sat.gnss_satellite_rough_range_mod1ms_ms
                                + sig.gnss_signal_fine_pseudorange_ms.unwrap())
                                * c;
                            let o = find(sig.satellite_id);
                            assert!((code - o.code).abs() < 1e-6, "{code} vs {}", o.code);
                            assert_eq!(sig.gnss_signal_cnr_dbhz.map(f64::from), o.cn0);
                            checked += 1;
                        }
                    }
                    Message::Msg1087(m) => {
                        for sat in m.data_segment.satellite_data.iter() {
                            let o = find(sat.satellite_id);
                            assert_eq!(sat.glonass_satellite_frequency_channel_number, Some(channel(o.sat)));
                            checked += 1;
                        }
                    }
                    Message::Msg1084(_) | Message::Msg1097(_) | Message::Msg1094(_) | Message::Msg1127(_) | Message::Msg1124(_) => {}
                    other => panic!("unexpected {other:?}"),
                }
            }
        }
    }
    assert!(checked > 50, "{checked} signals compared");
}

/// Runs the stream engine (integer network) over `rover` and `base` bytes.
fn run_streams(rover: &[u8], base: &[u8]) -> (Vec<u8>, StreamSummary) {
    host_stream_run(rover, base)
}

fn dle_position(frame: &[u8]) -> Option<[f64; 3]> {
    let p = Frame::of(frame).payload;
    let at = |k: usize| f64::from_le_bytes(p[12 + 8 * k..20 + 8 * k].try_into().unwrap());
    (p[10] & 4 != 0).then(|| [at(6), at(7), at(8)])
}

#[test]
fn a_replayed_real_scenario_runs_through_the_stream_engine() {
    let s = load_scenario(&shipped_manifest("matrtklib_static_nagoya")).unwrap();
    let streams = replay(&s, false, MsmKind::MSM7).unwrap();
    let (out, summary) = run_streams(&streams.rover, &streams.base);
    assert_eq!(summary.epochs as usize, s.rover.epochs.len());
    assert_eq!(summary.refused, 0, "{summary:?}");
    let frames = results(&out);
    assert_eq!(frames.len(), s.rover.epochs.len());
    // SD fixes near the surveyed rover (static, 1 m baseline).
    let truth = s.truth.as_ref().unwrap().at(s.rover.epochs[10].time).unwrap();
    let errors: Vec<f64> = frames
        .iter()
        .filter_map(|f| dle_position(f))
        .map(|p| ((p[0] - truth.x).powi(2) + (p[1] - truth.y).powi(2) + (p[2] - truth.z).powi(2)).sqrt())
        .collect();
    assert!(errors.len() as f64 > 0.95 * frames.len() as f64, "{} DLE fixes", errors.len());
    let mut sorted = errors.clone();
    sorted.sort_by(f64::total_cmp);
    eprintln!("stream DLE median 3D error {:.3} m over {} epochs", sorted[sorted.len() / 2], sorted.len());
    assert!(sorted[sorted.len() / 2] < 2.0);
    // A four-constellation SD fix: GGA with talker GN and quality 2, RMC in mode D (each
    // sentence from its `$`: the binary result frames sit between them).
    let text = String::from_utf8_lossy(&out);
    let sentences: Vec<&str> = text.split("\r\n").filter_map(|l| l.rfind('$').map(|k| &l[k..])).collect();
    let gga: Vec<&&str> = sentences.iter().filter(|l| l.get(3..7) == Some("GGA,")).collect();
    assert!(gga.len() >= errors.len(), "{} GGA sentences", gga.len());
    assert!(gga.iter().all(|l| l.starts_with("$GNGGA,") && l.split(',').nth(6) == Some("2")), "{:?}", gga.first());
    assert_eq!(sentences.iter().filter(|l| l.starts_with("$GNRMC,") && l.contains(",D,V*")).count(), gga.len());
    // Same again: deterministic to the bit.
    assert_eq!(run_streams(&streams.rover, &streams.base).0, out);
}

#[test]
fn damaged_streams_cost_only_the_damaged_frames() {
    let s = load_scenario(&shipped_manifest("matrtklib_static_nagoya")).unwrap();
    let streams = replay(&s, false, MsmKind::MSM7).unwrap();
    let (clean, _) = run_streams(&streams.rover, &streams.base);
    let clean = results(&clean);
    // Rover: flip a bit in every 10th RAWX frame, truncate every 25th, garbage after each.
    let mut rover = Vec::new();
    let mut rest: &[u8] = &streams.rover;
    let mut k = 0;
    let (mut flipped, mut cut) = (Vec::new(), Vec::new());
    while rest.len() > 8 {
        let len = 6 + u16::from_le_bytes([rest[4], rest[5]]) as usize + 2;
        let mut f = rest[..len].to_vec();
        if (f[2], f[3]) != ubx::RXM_RAWX {
            // Navigation subframes pass untouched; the epochs are counted by their RAWX.
            rover.extend_from_slice(&f);
            rest = &rest[len..];
            continue;
        }
        if k % 10 == 3 {
            f[40] ^= 0x10;
            flipped.push(k);
        }
        if k % 25 == 7 {
            f.truncate(len / 2);
            cut.push(k);
        }
        rover.extend_from_slice(&f);
        rover.extend_from_slice(&[0xB5, 0x00, 0x62, 0xFF, 0xB5]);
        rest = &rest[len..];
        k += 1;
    }
    // Base: garbage between the first frames, one flipped byte in a late frame.
    let mut base = vec![0xD3, 0x00, 0x13, 0x00];
    base.extend_from_slice(&streams.base);
    let late = base.len() * 9 / 10;
    base[late] ^= 0x01;
    let (out, summary) = run_streams(&rover, &base);
    let damaged = results(&out);
    assert_eq!(damaged.len(), clean.len() - flipped.len() - cut.iter().filter(|c| !flipped.contains(c)).count());
    assert!(summary.rover.bad_checksum as usize >= flipped.len());
    // Epochs before the first damaged frame are identical to the bit; later surviving epochs
    // differ only through the history the lost epochs took out of the window, so their
    // initial WLS fixes (no history but the seed) agree to the millimetre.
    let tag = |f: &[u8]| Frame::of(f).payload[..10].to_vec();
    let first_damage = flipped[0].min(cut[0]);
    for (d, c) in damaged.iter().zip(&clean).take(first_damage) {
        assert_eq!(d, c);
    }
    let initial = |f: &[u8]| {
        let p = Frame::of(f).payload;
        [0, 1, 2].map(|k| f64::from_le_bytes(p[12 + 8 * k..20 + 8 * k].try_into().unwrap()))
    };
    // (The damaged base frame, at 90 % of the base stream, changes base epochs after it.)
    for d in &damaged[..damaged.len() * 8 / 10] {
        let c = clean.iter().find(|c| tag(c) == tag(d)).unwrap();
        if Frame::of(d).payload[10] & 1 != 0 {
            let (a, b) = (initial(c), initial(d));
            assert!((0..3).all(|k| (a[k] - b[k]).abs() < 1e-3), "{a:?} vs {b:?}");
        }
    }
    // Random bytes: no panic, no output.
    let noise: Vec<u8> = (0..20_000u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8).collect();
    let (out, _) = run_streams(&noise, &noise);
    assert!(results(&out).is_empty());
}

#[test]
fn observations_beyond_an_epochs_capacity_are_counted_in_the_summary() {
    let s = load_scenario(&shipped_manifest("matrtklib_static_nagoya")).unwrap();
    let streams = replay(&s, false, MsmKind::MSM7).unwrap();
    // The first RXM-RAWX gets 64 more measurements (GPS and BeiDou PRNs 1-32, trkStat valid).
    let mut rover = Vec::new();
    let mut rest: &[u8] = &streams.rover;
    let mut widened = None;
    while rest.len() > 8 {
        let len = 6 + u16::from_le_bytes([rest[4], rest[5]]) as usize + 2;
        let (frame, tail) = rest.split_at(len);
        rest = tail;
        if (frame[2], frame[3]) != ubx::RXM_RAWX || widened.is_some() {
            rover.extend_from_slice(frame);
            continue;
        }
        let mut payload = frame[6..len - 2].to_vec();
        let real = usize::from(payload[11]);
        let mut satellites: std::collections::HashSet<(u8, u8)> = payload[16..].chunks(32).map(|m| (m[20], m[21])).collect();
        for (gnss, prn) in (1..=32u8).flat_map(|p| [(0u8, p), (3u8, p)]) {
            satellites.insert((gnss, prn));
            let mut m = [0u8; 32];
            m[..8].copy_from_slice(&2.2e7f64.to_le_bytes());
            (m[20], m[21], m[26], m[30]) = (gnss, prn, 40, 1);
            payload.extend_from_slice(&m);
        }
        payload[11] = (real + 64) as u8;
        let mut body = vec![frame[2], frame[3]];
        body.extend_from_slice(&(payload.len() as u16).to_le_bytes());
        body.extend_from_slice(&payload);
        rover.extend_from_slice(&ubx::SYNC);
        rover.extend_from_slice(&body);
        rover.extend_from_slice(&ubx::checksum(&body));
        widened = Some(satellites.len());
    }
    let satellites = widened.unwrap();
    assert!(satellites > 64, "{satellites}");
    let (_, summary) = run_streams(&rover, &streams.base);
    // The epoch keeps 64 satellites (an extra measurement of a real one replaces it); the
    // others are dropped and counted.
    assert_eq!(summary.dropped_observations as usize, satellites - 64, "{summary:?}");
    assert_eq!(summary.evicted_ephemerides, 0);
    assert_eq!(run_streams(&streams.rover, &streams.base).1.dropped_observations, 0);
}

#[test]
fn gps_lnav_subframes_carry_the_ephemeris() {
    use shared_model::wire::lnav::{encode, LnavAssembler};
    let mut checked = 0;
    for name in ["matrtklib_static_nagoya", "smartloc_berlin_excerpt"] {
        let s = load_scenario(&shipped_manifest(name)).unwrap();
        for e in &s.nav.ephemerides {
            let Ephemeris::Kepler(k) = e else { continue };
            if k.sat.constellation != shared_model::gnss::satellite::Constellation::Gps {
                continue;
            }
            // Through UBX framing, subframes in reverse order, then decoded a day later.
            let mut assembler = LnavAssembler::new();
            let mut buf = [0u8; 64];
            for subframe in encode(k).iter().rev() {
                let n = ubx::encode_gps_sfrbx(k.sat.prn, subframe, &mut buf).unwrap();
                let mut d = ubx::FrameDecoder::<128>::new();
                d.push(&buf[..n]);
                let (prn, words) = ubx::parse_gps_sfrbx(Frame::of(d.next_frame().unwrap()).payload).unwrap();
                assembler.push(prn, &words);
            }
            let mut back = Vec::new();
            assembler.take_complete(k.toe.add_seconds(86_400.0), |e| back.push(e));
            assert_eq!(back.len(), 1, "{:?}", k.sat);
            let b = Ephemeris::Kepler(back[0]);
            let t = k.toe.add_seconds(600.0);
            let (x, y) = (e.state_at(t).unwrap(), b.state_at(t).unwrap());
            assert!((x.pos - y.pos).norm() < 0.05, "{:?}: {} m", k.sat, (x.pos - y.pos).norm());
            assert!((x.clock_bias - y.clock_bias).abs() * 3e8 < 0.05);
            assert_eq!((back[0].toe, back[0].iode, back[0].healthy), (k.toe, k.iode, k.healthy));
            checked += 1;
        }
    }
    assert!(checked >= 10, "{checked} GPS ephemerides");
    // A corrupted preamble is ignored.
    let mut a = LnavAssembler::new();
    let mut bad = [0u32; 10];
    bad[0] = 0x12 << 22;
    a.push(1, &bad);
    let mut n = 0;
    a.take_complete(shared_model::gnss::time::GpsTime::new(2300, 0.0), |_| n += 1);
    assert_eq!(n, 0);
}

/// Without a base the rover's own ionosphere page (LNAV subframe 4 page 18) sets the
/// Klobuchar model of the UD fixes: the replayed page changes them, and they stay close to
/// the surveyed position.
#[test]
fn the_rovers_ionosphere_page_drives_ud_mode() {
    let s = load_scenario(&shipped_manifest("matrtklib_static_nagoya")).unwrap();
    assert!(s.nav.klobuchar.is_some(), "the navigation file carries Klobuchar coefficients");
    let streams = replay(&s, true, MsmKind::MSM7).unwrap();
    // The same rover stream without its first frame, the ionosphere page.
    let mut d = ubx::FrameDecoder::<4096>::new();
    d.push(&streams.rover[..64]);
    let page = d.next_frame().unwrap();
    assert_eq!((Frame::of(page).class, Frame::of(page).id), ubx::RXM_SFRBX);
    let without_page = &streams.rover[page.len()..];
    let (with, _) = run_streams(&streams.rover, &streams.base);
    let (default, _) = run_streams(without_page, &streams.base);
    let (a, b) = (results(&with), results(&default));
    assert_eq!(a.len(), b.len());
    let truth = s.truth.as_ref().unwrap().at(s.rover.epochs[10].time).unwrap();
    let error = |p: [f64; 3]| ((p[0] - truth.x).powi(2) + (p[1] - truth.y).powi(2) + (p[2] - truth.z).powi(2)).sqrt();
    let (mut moved, mut errors) = (0, Vec::new());
    for (x, y) in a.iter().zip(&b) {
        if let (Some(p), Some(q)) = (dle_position(x), dle_position(y)) {
            moved += usize::from(error(p) - error(q) != 0.0);
            errors.push(error(p));
        }
    }
    assert!(errors.len() as f64 > 0.9 * a.len() as f64, "{} UD fixes of {}", errors.len(), a.len());
    assert!(moved as f64 > 0.9 * errors.len() as f64, "the broadcast coefficients changed {moved} of {} fixes", errors.len());
    errors.sort_by(f64::total_cmp);
    eprintln!("UD stream DLE median 3D error {:.2} m", errors[errors.len() / 2]);
    assert!(errors[errors.len() / 2] < 15.0);
}

/// Which RXM-RAWX frame (counted from 0) gets which pseudoranges.
type CodeEdit = (usize, fn(f64) -> f64);

/// `rover` with the pseudoranges of the RXM-RAWX frames `which` (counted from 0) replaced by
/// `code(original)`, checksums recomputed: damaged data that passes the framing.
fn with_codes(rover: &[u8], which: &[CodeEdit]) -> Vec<u8> {
    let mut out = Vec::new();
    let mut rest = rover;
    let mut k = 0;
    while rest.len() > 8 {
        let len = 6 + u16::from_le_bytes([rest[4], rest[5]]) as usize + 2;
        let (frame, tail) = rest.split_at(len);
        rest = tail;
        if (frame[2], frame[3]) != ubx::RXM_RAWX {
            out.extend_from_slice(frame);
            continue;
        }
        let mut body = frame[2..len - 2].to_vec();
        if let Some((_, code)) = which.iter().find(|(n, _)| *n == k) {
            for m in body[4 + 16..].chunks_mut(32) {
                let c = code(f64::from_le_bytes(m[..8].try_into().unwrap()));
                m[..8].copy_from_slice(&c.to_le_bytes());
            }
        }
        out.extend_from_slice(&ubx::SYNC);
        out.extend_from_slice(&body);
        out.extend_from_slice(&ubx::checksum(&body));
        k += 1;
    }
    out
}

#[test]
fn checksum_valid_impossible_pseudoranges_cost_only_their_epochs() {
    let s = load_scenario(&shipped_manifest("matrtklib_static_nagoya")).unwrap();
    let streams = replay(&s, false, MsmKind::MSM7).unwrap();
    let (clean, _) = run_streams(&streams.rover, &streams.base);
    let clean = results(&clean);
    // Beyond every orbit (1e21 m, +f64::MAX, −1e300: refused at decoding), and a 10 ms jump of
    // every pseudorange (plausible values, no receiver clock jumps that far: the epoch is
    // refused, the clock repair's state kept). With overflow checks on (test profile).
    let damaged = with_codes(&streams.rover, &[(20, |_| 1e21), (40, |_| f64::MAX), (41, |_| -1e300), (60, |c| c + 10.0 * MILLISECOND_RANGE)]);
    let (out, summary) = run_streams(&damaged, &streams.base);
    let frames = results(&out);
    assert_eq!(frames.len(), clean.len(), "{summary:?}");
    let implausible: usize = [20, 40, 41].iter().map(|k| s.rover.epochs[*k].observations.len()).sum();
    assert_eq!(summary.implausible_observations as usize, implausible, "{summary:?}");
    let flags = |f: &[u8]| Frame::of(f).payload[10];
    let tow = |f: &[u8]| f64::from_le_bytes(Frame::of(f).payload[2..10].try_into().unwrap());
    for (k, (d, c)) in frames.iter().zip(&clean).enumerate() {
        assert!(tow(d).is_finite() && tow(d) == tow(c), "epoch {k}: tow {} against {}", tow(d), tow(c));
        if [20, 40, 41, 60].contains(&k) {
            assert_eq!(flags(d) & 1, 0, "epoch {k}: no fix from damaged pseudoranges");
        } else if k < 20 {
            assert_eq!(d, c, "epoch {k}: before the first damage, bit for bit");
        } else {
            assert_eq!(flags(d) & 5, 5, "epoch {k}: every later epoch has its initial and DLE fix");
        }
    }
}
