//! A window over a stream of time-tagged records read in file order (base epochs, truth
//! samples): the records around a time that moves forward, found as if the whole file had been
//! read and sorted, with memory bounded by the window.

use crate::error::IngestError;
use shared_model::gnss::time::GpsTime;
use std::collections::VecDeque;

/// A record with a time tag.
pub trait Timed {
    /// Its time.
    fn time(&self) -> GpsTime;
}

/// Records of the stream `I` held in time order: ahead of the time asked for, the window
/// reads until it holds `lookahead` records at or after it; behind it, it keeps `history`
/// records. [`TimeWindow::around`] then equals the search in the whole file sorted (stably, by
/// time) as long as no record is out of order by more than `lookahead` places and the times
/// asked for step back by fewer than `history` records.
pub struct TimeWindow<T, I> {
    source: I,
    records: VecDeque<T>,
    lookahead: usize,
    history: usize,
}

impl<T: Timed, I: Iterator<Item = Result<T, IngestError>>> TimeWindow<T, I> {
    /// The window over `source`.
    pub fn new(source: I, lookahead: usize, history: usize) -> Self {
        TimeWindow { source, records: VecDeque::new(), lookahead: lookahead.max(1), history }
    }

    /// The latest record before `t` and the earliest at or after it; a read error of the stream
    /// is returned.
    pub fn around(&mut self, t: GpsTime) -> Result<[Option<&T>; 2], IngestError> {
        let at_or_after = |records: &VecDeque<T>| records.iter().rev().take_while(|r| r.time().diff(t) >= 0.0).count();
        while at_or_after(&self.records) < self.lookahead {
            let Some(record) = self.source.next().transpose()? else { break };
            let i = self.records.partition_point(|r| r.time().diff(record.time()) <= 0.0);
            self.records.insert(i, record);
        }
        while self.records.len() - at_or_after(&self.records) > self.history {
            self.records.pop_front();
        }
        let i = self.records.partition_point(|r| r.time().diff(t) < 0.0);
        Ok([i.checked_sub(1).and_then(|k| self.records.get(k)), self.records.get(i)])
    }

    /// The stream, with what the window has not read yet.
    pub fn into_source(self) -> I {
        self.source
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Clone, Copy, PartialEq)]
    struct At(f64, u32);

    impl Timed for At {
        fn time(&self) -> GpsTime {
            GpsTime::new(2000, self.0)
        }
    }

    /// The whole-file answer: stable sort, then the search.
    fn sorted_around(records: &[At], t: f64) -> [Option<At>; 2] {
        let mut sorted = records.to_vec();
        sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
        let i = sorted.partition_point(|r| r.0 < t);
        [i.checked_sub(1).map(|k| sorted[k]), sorted.get(i).copied()]
    }

    #[test]
    fn the_window_answers_as_the_sorted_file_within_its_bounds() {
        // Two records per second (equal times in file order), a third at 42 s, a few records
        // swapped by up to 3 places; the times asked for advance by 0.4 s and step back by
        // 1.5 s twice (3 records, within the history of 4).
        let mut records: Vec<At> = (0..200).map(|k| At(f64::from(k / 2), k)).collect();
        records.insert(86, At(42.0, 999));
        records.swap(10, 13);
        records.swap(50, 52);
        let mut window = TimeWindow::new(records.clone().into_iter().map(Ok), 4, 4);
        let mut times: Vec<f64> = (0..260).map(|k| -1.0 + 0.4 * f64::from(k)).collect();
        times.insert(120, 45.5);
        times.insert(200, 77.6);
        for t in times {
            let got = window.around(GpsTime::new(2000, t)).unwrap().map(|r| r.copied());
            assert_eq!(got, sorted_around(&records, t), "at {t}");
        }
    }

    #[test]
    fn a_read_error_is_returned() {
        let source = vec![Ok(At(0.0, 0)), Err(IngestError::file(std::path::Path::new("x"), "bad"))].into_iter();
        let mut window = TimeWindow::new(source, 2, 2);
        assert!(window.around(GpsTime::new(2000, 0.5)).is_err());
    }
}
