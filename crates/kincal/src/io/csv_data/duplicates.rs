//! Repeated readings of a measurement CSV: the same (pose, chuck, sphere) pairing, (pose, sphere)
//! position or pose seen again.

use std::collections::HashMap;

use crate::measure::measurement::{Dataset, Observation, Reading};

/// What identifies a repeated reading: (kind, pose id, chuck, sphere).
pub(super) type Key = (u8, u64, usize, usize);

#[inline]
pub(super) fn key_of(r: &Reading) -> Key {
    match r.observation {
        Observation::BallBar { chuck, sphere, .. } => (0, r.pose_id, chuck, sphere),
        Observation::Position { sphere, .. } => (1, r.pose_id, 0, sphere),
        Observation::Pose { .. } => (2, r.pose_id, 0, 0),
        Observation::Socket { sphere, socket } => (3, r.pose_id, socket, sphere),
        Observation::Distance { a, b, .. } => (4, r.pose_id, a, b),
        Observation::Prior { unknown, .. } => (5, r.pose_id, unknown, 0),
    }
}

/// Finds repeated readings. While pose ids do not decrease (the usual file), only the current
/// pose id's readings are kept; after that, every reading's key, in a map.
#[derive(Default)]
pub(super) struct Duplicates {
    run: Vec<(Key, usize)>,
    map: Option<HashMap<Key, usize>>,
}

/// Readings of one pose id searched one by one before the map takes over.
const MAX_RUN: usize = 64;

impl Duplicates {
    /// The line of an earlier reading with `key`, if any; records this one (reading number
    /// `data.len()`, at `line`).
    pub fn earlier(&mut self, key: Key, line: usize, data: &Dataset) -> Option<usize> {
        if self.map.is_none() {
            let pose = self.run.first().map(|(k, _)| k.1);
            if pose.is_some_and(|p| key.1 < p) || self.run.len() >= MAX_RUN {
                let mut map = HashMap::with_capacity(2 * data.len());
                for (r, reading) in data.readings().iter().enumerate() {
                    // Every reading taken in so far has its line.
                    let line = data.reading_ref(r).line.unwrap_or(r + 1);
                    map.entry(key_of(reading)).or_insert(line);
                }
                self.map = Some(map);
            } else if pose.is_some_and(|p| key.1 > p) {
                self.run.clear();
            }
        }
        if let Some(map) = &mut self.map {
            return match map.entry(key) {
                std::collections::hash_map::Entry::Occupied(e) => Some(*e.get()),
                std::collections::hash_map::Entry::Vacant(v) => {
                    v.insert(line);
                    None
                }
            };
        }
        match self.run.iter().find(|(k, _)| *k == key) {
            Some(&(_, first)) => Some(first),
            None => {
                self.run.push((key, line));
                None
            }
        }
    }
}
