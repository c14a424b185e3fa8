//! Work over many scenarios on several cores with the results in the input's order, so that
//! what a command writes does not depend on how many threads it ran on.

use std::sync::atomic::{AtomicUsize, Ordering};

/// The machine's cores (1 when unknown): the default thread count of the commands.
pub fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// `f` of every item, on up to `threads` threads (at least one; one runs on the caller's
/// thread), each taking the next item not yet taken; the results in the items' order. A panic
/// in `f` is passed on.
pub fn map_in_order<T: Sync, R: Send>(items: &[T], threads: usize, f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let threads = threads.clamp(1, items.len().max(1));
    if threads == 1 {
        return items.iter().map(f).collect();
    }
    let next = AtomicUsize::new(0);
    let mut done: Vec<(usize, R)> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let k = next.fetch_add(1, Ordering::Relaxed);
                        let Some(item) = items.get(k) else { break mine };
                        mine.push((k, f(item)));
                    }
                })
            })
            .collect();
        workers.into_iter().flat_map(|w| w.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic))).collect()
    });
    done.sort_by_key(|(k, _)| *k);
    done.into_iter().map(|(_, r)| r).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_come_in_the_items_order_whatever_the_threads() {
        let items: Vec<u64> = (0..200).collect();
        // Uneven work, so that the threads finish out of order.
        let slow_square = |x: &u64| {
            std::thread::sleep(std::time::Duration::from_micros((x * 7919) % 300));
            x * x
        };
        let expected: Vec<u64> = items.iter().map(|x| x * x).collect();
        for threads in [0, 1, 2, 7, 500] {
            assert_eq!(map_in_order(&items, threads, slow_square), expected, "{threads} threads");
        }
        assert!(map_in_order(&[] as &[u64], 4, slow_square).is_empty());
    }
}
