//! Configuring a u-blox receiver for DLE-PVT's input at boot: RXM-RAWX and RXM-SFRBX on the
//! port the co-processor listens to, every measurement, at the chosen measurement period.
//!
//! A generation-9 receiver (F9) takes one UBX-CFG-VALSET in its RAM layer; an M8 refuses that
//! (UBX-ACK-NAK) and takes UBX-CFG-MSG for each message on the current port and UBX-CFG-RATE.
//! Every command is answered with UBX-ACK-ACK or UBX-ACK-NAK naming its class and id;
//! [`Configurator`] sends them in turn, resends one that is not answered within a timeout, and
//! ends with a [`ConfigStatus`]: configured (and how), refused, or no answer (a receiver that
//! never answers costs `(retries + 1) × timeout` per command it is sent, then the stream is
//! read as it comes). It is driven by the caller, who owns the port and the clock.

use crate::wire::ubx::{checksum, Frame, RXM_RAWX, RXM_SFRBX, SYNC};

/// UBX-CFG-VALSET (generation 9).
pub const CFG_VALSET: (u8, u8) = (0x06, 0x8A);
/// UBX-CFG-MSG (M8 and earlier): a message's output rate.
pub const CFG_MSG: (u8, u8) = (0x06, 0x01);
/// UBX-CFG-RATE (M8 and earlier): the measurement period.
pub const CFG_RATE: (u8, u8) = (0x06, 0x08);
/// UBX-ACK-ACK and UBX-ACK-NAK: the answer to a CFG command, its class and id the payload.
pub const ACK_ACK: (u8, u8) = (0x05, 0x01);
/// See [`ACK_ACK`].
pub const ACK_NAK: (u8, u8) = (0x05, 0x00);

/// Configuration keys of generation 9 (u-blox F9 interface description): RXM-RAWX and
/// RXM-SFRBX output rate on UART1 (U1, every n-th solution), measurement period (U2, ms).
const KEY_RAWX_UART1: u32 = 0x2091_02A5;
const KEY_SFRBX_UART1: u32 = 0x2091_0232;
const KEY_RATE_MEAS: u32 = 0x3021_0001;

/// The longest command frame: VALSET with its three keys.
const COMMAND_BYTES: usize = 8 + 4 + 3 * 4 + 1 + 1 + 2;

/// One configuration command: its whole frame, and the class and id its answer names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Command {
    frame: [u8; COMMAND_BYTES],
    len: usize,
    /// Class and id of the command (what ACK-ACK / ACK-NAK carry).
    pub id: (u8, u8),
}

impl Command {
    /// The frame `class, id, payload` (the payload at most `COMMAND_BYTES − 8` bytes, as every
    /// command here is).
    fn new(id: (u8, u8), payload: &[u8]) -> Command {
        let mut frame = [0; COMMAND_BYTES];
        let len = (8 + payload.len()).min(COMMAND_BYTES);
        let (class_id, length) = ([id.0, id.1], (payload.len() as u16).to_le_bytes());
        for (slot, &b) in frame.iter_mut().zip([&SYNC[..], &class_id, &length, payload].into_iter().flatten()) {
            *slot = b;
        }
        let ck = checksum(frame.get(2..len - 2).unwrap_or(&[]));
        if let Some(tail) = frame.get_mut(len - 2..len) {
            tail.copy_from_slice(&ck);
        }
        Command { frame, len, id }
    }

    /// The bytes to send.
    pub fn bytes(&self) -> &[u8] {
        self.frame.get(..self.len).unwrap_or(&[])
    }
}

/// Generation 9: RAWX and SFRBX every measurement on UART1, a measurement every `period_ms`
/// (UBX-CFG-VALSET, version 0, RAM layer).
pub fn valset_raw_output(period_ms: u16) -> Command {
    let mut p = [0u8; 4 + 3 * 4 + 1 + 1 + 2];
    p[..4].copy_from_slice(&[0, 0x01, 0, 0]);
    p[4..8].copy_from_slice(&KEY_RAWX_UART1.to_le_bytes());
    p[8] = 1;
    p[9..13].copy_from_slice(&KEY_SFRBX_UART1.to_le_bytes());
    p[13] = 1;
    p[14..18].copy_from_slice(&KEY_RATE_MEAS.to_le_bytes());
    p[18..20].copy_from_slice(&period_ms.to_le_bytes());
    Command::new(CFG_VALSET, &p)
}

/// M8: `message` every measurement on the port the command arrives on (UBX-CFG-MSG).
pub fn cfg_msg(message: (u8, u8)) -> Command {
    Command::new(CFG_MSG, &[message.0, message.1, 1])
}

/// M8: a measurement every `period_ms`, a solution every measurement, GPS time
/// (UBX-CFG-RATE).
pub fn cfg_rate(period_ms: u16) -> Command {
    let [lo, hi] = period_ms.to_le_bytes();
    Command::new(CFG_RATE, &[lo, hi, 1, 0, 1, 0])
}

/// How the configuration ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConfigStatus {
    /// Every command acknowledged: by a generation-9 receiver (VALSET) or an M8 (CFG-MSG,
    /// CFG-RATE).
    Configured {
        /// Whether VALSET was taken.
        generation9: bool,
    },
    /// The receiver refused the command of this class and id (and VALSET before it).
    Refused((u8, u8)),
    /// No answer to the command of this class and id, however often sent.
    NoAnswer((u8, u8)),
}

/// What the caller does next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    /// Send these bytes on the receiver's port now.
    Send(Command),
    /// Pass the receiver's frames to [`Configurator::on_frame`] and ask again.
    Wait,
    /// Finished.
    Done(ConfigStatus),
}

/// The boot-time configuration's state: which command, how often sent, when last.
#[derive(Debug, Clone, Copy)]
pub struct Configurator {
    period_ms: u16,
    timeout: u64,
    retries: u8,
    /// The command in flight: 0 the VALSET, then the M8 commands 1..=3.
    command: usize,
    sends: u8,
    sent_at: Option<u64>,
    done: Option<ConfigStatus>,
}

impl Configurator {
    /// A configuration for a measurement every `period_ms`, resending a command not answered
    /// within `timeout` clock units `retries` times.
    pub fn new(period_ms: u16, timeout: u64, retries: u8) -> Configurator {
        Configurator { period_ms, timeout, retries, command: 0, sends: 0, sent_at: None, done: None }
    }

    fn current(&self) -> Command {
        match self.command {
            0 => valset_raw_output(self.period_ms),
            1 => cfg_msg(RXM_RAWX),
            2 => cfg_msg(RXM_SFRBX),
            _ => cfg_rate(self.period_ms),
        }
    }

    /// What to do at time `now` (any monotonic clock, the unit of the timeout).
    pub fn step(&mut self, now: u64) -> Step {
        if let Some(status) = self.done {
            return Step::Done(status);
        }
        let due = self.sent_at.is_none_or(|t| now.saturating_sub(t) >= self.timeout);
        if !due {
            return Step::Wait;
        }
        if self.sends > self.retries {
            let status = ConfigStatus::NoAnswer(self.current().id);
            self.done = Some(status);
            return Step::Done(status);
        }
        self.sends += 1;
        self.sent_at = Some(now);
        Step::Send(self.current())
    }

    /// A verified frame from the receiver: an answer to the command in flight moves on.
    pub fn on_frame(&mut self, frame: &[u8]) {
        let f = Frame::of(frame);
        let acked = match ((f.class, f.id), f.payload) {
            (ACK_ACK, &[class, id]) => (class, id) == self.current().id,
            (ACK_NAK, &[class, id]) if (class, id) == self.current().id => {
                // An M8 does not know VALSET: its own commands follow; other refusals end it.
                if self.command == 0 {
                    self.next(1);
                } else {
                    self.done = Some(ConfigStatus::Refused((class, id)));
                }
                return;
            }
            _ => false,
        };
        if acked {
            match self.command {
                0 => self.done = Some(ConfigStatus::Configured { generation9: true }),
                3 => self.done = Some(ConfigStatus::Configured { generation9: false }),
                c => self.next(c + 1),
            }
        }
    }

    fn next(&mut self, command: usize) {
        self.command = command;
        self.sends = 0;
        self.sent_at = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::vec::Vec;

    /// The same commands as serialized by pyubx2 1.4.0 (`UBXMessage.config_set(layers=1, ...)`
    /// with the three keys, CFG-MSG from its 3-byte payload `02 15 01`,
    /// `UBXMessage("CFG", "CFG-RATE", SET, measRate=1000, navRate=1, timeRef=1)`): an
    /// encoder we did not write.
    #[test]
    fn commands_are_the_bytes_an_independent_encoder_writes() {
        let hex = |c: Command| c.bytes().iter().map(|b| format!("{b:02x}")).collect::<String>();
        assert_eq!(hex(valset_raw_output(1000)), "b562068a140000010000a502912001320291200101002130e8032110");
        assert_eq!(hex(cfg_rate(1000)), "b56206080600e803010001000139");
        assert_eq!(hex(cfg_msg(RXM_RAWX)), "b562060103000215012270");
    }

    fn ack(nak: bool, id: (u8, u8)) -> Vec<u8> {
        let kind = if nak { ACK_NAK } else { ACK_ACK };
        let c = Command::new(kind, &[id.0, id.1]);
        c.bytes().to_vec()
    }

    /// Runs `c` against a receiver answering with `answer(command)` after `delay` clock units;
    /// returns the commands sent (with resends) and the status (`None`: not ended in time).
    fn run(mut c: Configurator, answer: impl Fn((u8, u8)) -> Option<bool>, delay: u64) -> (Vec<(u8, u8)>, Option<ConfigStatus>) {
        let mut sent = Vec::new();
        let mut pending: Vec<(u64, Vec<u8>)> = Vec::new();
        for now in 0..100_000u64 {
            for (_, frame) in pending.iter().filter(|(t, _)| *t == now) {
                c.on_frame(frame);
            }
            match c.step(now) {
                Step::Send(cmd) => {
                    sent.push(cmd.id);
                    if let Some(nak) = answer(cmd.id) {
                        pending.push((now + delay, ack(!nak, cmd.id)));
                    }
                }
                Step::Wait => {}
                Step::Done(status) => return (sent, Some(status)),
            }
        }
        (sent, None)
    }

    #[test]
    fn a_generation_9_receiver_takes_valset() {
        let (sent, status) = run(Configurator::new(200, 50, 2), |_| Some(true), 10);
        assert_eq!((sent, status), (vec![CFG_VALSET], Some(ConfigStatus::Configured { generation9: true })));
    }

    #[test]
    fn an_m8_refuses_valset_and_takes_its_own_commands() {
        let (sent, status) = run(Configurator::new(200, 50, 2), |id| Some(id != CFG_VALSET), 10);
        assert_eq!((sent, status), (vec![CFG_VALSET, CFG_MSG, CFG_MSG, CFG_RATE], Some(ConfigStatus::Configured { generation9: false })));
    }

    #[test]
    fn a_silent_receiver_is_asked_again_then_given_up() {
        let (sent, status) = run(Configurator::new(200, 50, 2), |_| None, 10);
        assert_eq!((sent, status), (vec![CFG_VALSET; 3], Some(ConfigStatus::NoAnswer(CFG_VALSET))));
        // A late answer to an earlier send still counts; one after the last timeout does not.
        let (sent, status) = run(Configurator::new(200, 50, 2), |_| Some(true), 60);
        assert_eq!((sent, status), (vec![CFG_VALSET; 2], Some(ConfigStatus::Configured { generation9: true })));
        let (_, status) = run(Configurator::new(200, 50, 2), |_| Some(true), 151);
        assert_eq!(status, Some(ConfigStatus::NoAnswer(CFG_VALSET)));
    }

    #[test]
    fn a_refusal_of_an_m8_command_ends_it_and_other_answers_are_ignored() {
        let (sent, status) = run(Configurator::new(200, 50, 2), |id| Some(id == CFG_MSG), 10);
        assert_eq!((sent, status), (vec![CFG_VALSET, CFG_MSG, CFG_MSG, CFG_RATE], Some(ConfigStatus::Refused(CFG_RATE))));
        // An ACK naming another command does not move the configuration on.
        let mut c = Configurator::new(200, 50, 0);
        assert!(matches!(c.step(0), Step::Send(_)));
        c.on_frame(&ack(false, CFG_RATE));
        c.on_frame(&[0xB5, 0x62, 0x05, 0x01]);
        assert_eq!(c.step(10), Step::Wait);
        assert_eq!(c.step(50), Step::Done(ConfigStatus::NoAnswer(CFG_VALSET)));
    }
}
