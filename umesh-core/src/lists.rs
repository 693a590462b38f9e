//! Lists of `u32` per key in one buffer (compressed sparse rows): a
//! vertex's incident faces or corners, a face's owned vertices.
//!
//! Built by counting, a prefix sum and a fill, in two passes over
//! `(key, item)` pairs; the items of a key keep the pairs' order.

/// For each key in `0..keys()`, a list of `u32` items, all in one buffer.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Lists {
    /// `items[offsets[k] .. offsets[k + 1]]` is key `k`'s list.
    offsets: Vec<u32>,
    items: Vec<u32>,
}

impl Lists {
    /// The lists of `keys` keys from `(key, item)` pairs, each key below
    /// `keys`; a key's items are in the order the pairs give them. The pairs
    /// are iterated twice (once to count, once to fill).
    ///
    /// # Panics
    /// When a key is `keys` or more, or there are `u32::MAX` items or more.
    #[must_use]
    pub fn from_pairs(keys: usize, pairs: impl Iterator<Item = (u32, u32)> + Clone) -> Self {
        let mut offsets = vec![0u32; keys + 1];
        for (k, _) in pairs.clone() {
            offsets[k as usize + 1] += 1;
        }
        for k in 0..keys {
            offsets[k + 1] += offsets[k];
        }
        let mut fill = offsets.clone();
        let mut items = vec![0u32; offsets[keys] as usize];
        for (k, x) in pairs {
            let at = &mut fill[k as usize];
            items[*at as usize] = x;
            *at += 1;
        }
        Self { offsets, items }
    }

    /// For each of `vertices` vertices, the corners of `triangles` at it, as
    /// `triangle · 3 + corner`, ascending.
    ///
    /// # Panics
    /// When a triangle has an index of `vertices` or more.
    #[must_use]
    pub fn corners(triangles: &[[u32; 3]], vertices: usize) -> Self {
        let pairs = triangles
            .iter()
            .enumerate()
            .flat_map(|(f, t)| t.iter().enumerate().map(move |(k, &v)| (v, (f * 3 + k) as u32)));
        Self::from_pairs(vertices, pairs)
    }

    /// Key `k`'s list.
    ///
    /// # Panics
    /// When `k` is not below [`Lists::keys`].
    #[must_use]
    pub fn of(&self, k: usize) -> &[u32] {
        &self.items[self.offsets[k] as usize..self.offsets[k + 1] as usize]
    }

    /// Key `k`'s list, to reorder in place.
    ///
    /// # Panics
    /// When `k` is not below [`Lists::keys`].
    pub fn of_mut(&mut self, k: usize) -> &mut [u32] {
        &mut self.items[self.offsets[k] as usize..self.offsets[k + 1] as usize]
    }

    /// The number of keys.
    #[must_use]
    pub fn keys(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn lists_hold_each_pair_once_in_order(
            keys in 0usize..20,
            raw in prop::collection::vec((any::<prop::sample::Index>(), any::<u32>()), 0..200),
        ) {
            let pairs: Vec<(u32, u32)> = if keys == 0 {
                Vec::new()
            } else {
                raw.iter().map(|(k, x)| (k.index(keys) as u32, *x)).collect()
            };
            let lists = Lists::from_pairs(keys, pairs.iter().copied());
            prop_assert_eq!(lists.keys(), keys);
            for k in 0..keys {
                let expected: Vec<u32> =
                    pairs.iter().filter(|p| p.0 as usize == k).map(|p| p.1).collect();
                prop_assert_eq!(lists.of(k), &expected[..]);
            }
            let held: usize = (0..keys).map(|k| lists.of(k).len()).sum();
            prop_assert_eq!(held, pairs.len());
        }
    }

    #[test]
    fn corners_of_a_quad() {
        let lists = Lists::corners(&[[0, 1, 2], [0, 2, 3]], 5);
        assert_eq!(lists.of(0), &[0, 3]);
        assert_eq!(lists.of(1), &[1]);
        assert_eq!(lists.of(2), &[2, 4]);
        assert_eq!(lists.of(3), &[5]);
        assert!(lists.of(4).is_empty());
    }

    #[test]
    fn a_list_reorders_in_place() {
        let mut lists = Lists::from_pairs(2, [(1, 9), (0, 4), (1, 3)].into_iter());
        lists.of_mut(1).sort_unstable();
        assert_eq!(lists.of(1), &[3, 9]);
        assert_eq!(lists.of(0), &[4]);
    }
}
