//! Known-answer self-test: one real broadcast ephemeris and the epoch at which the firmware
//! evaluates it at boot. The host computes the same; the system test compares the raw bits
//! printed by the firmware under QEMU with the host's (bit-exactness of the core on both
//! targets).

use crate::gnss::ephemeris::{Ephemeris, EphemerisError, KeplerEphemeris, SatState};
use crate::gnss::satellite::{Constellation, SatId};
use crate::gnss::time::GpsTime;

/// GPS PRN 21 of the UCR navigation file `COM3_200712.nav` (toe 2020-07-12 02:00:00 GPST).
pub fn reference_ephemeris() -> KeplerEphemeris {
    let t = GpsTime::new(2114, 7200.0);
    KeplerEphemeris {
        sat: SatId { constellation: Constellation::Gps, prn: 21 },
        toc: t,
        toe: t,
        toe_sow: 7200.0,
        af: [0.225_934_199_989e-4, 0.454_747_350_886e-11, 0.0],
        iode: 17,
        crs: 0.215_625e2,
        delta_n: 0.442_982_737_723e-8,
        m0: -0.231_138_821_332e1,
        cuc: 0.145_286_321_640e-5,
        e: 0.238_059_719_559e-1,
        cus: 0.568_293_035_030e-5,
        sqrt_a: 0.515_510_982_132e4,
        cic: 0.212_341_547_012e-6,
        omega0: 0.212_462_400_870e1,
        cis: 0.292_435_288_429e-6,
        i0: 0.953_620_886_389,
        crc: 0.257_406_25e3,
        omega: -0.131_343_587_669e1,
        omega_dot: -0.782_532_595_624e-8,
        idot: 0.367_515_308_488e-9,
        group_delay: -0.102_445_483_208e-7,
        healthy: true,
    }
}

/// The self-test's answer: the satellite state of [`reference_ephemeris`] at GPS week 2114,
/// TOW 7000 s.
pub fn reference_state() -> Result<SatState, EphemerisError> {
    Ephemeris::Kepler(reference_ephemeris()).state_at(GpsTime::new(2114, 7000.0))
}
