//! [`SortedMap`]: the crate's map, a sorted vector of pairs.
//!
//! The maps here are small (reject reasons, quantities, pose numbers of a
//! table), looked up by binary search and iterated in key order, as
//! `BTreeMap` would. A vector instead of a B-tree keeps the wasm module
//! smaller: the B-tree's node code was 10 KiB of it, for five key types.
//!
//! May import: `order` only.

use std::borrow::Borrow;
use std::fmt;

use serde::de::{Deserialize, Deserializer, MapAccess, Visitor};
use serde::ser::{Serialize, SerializeMap, Serializer};

/// Keys in increasing order, each once. Serialized as a map (a JSON object
/// with the keys in order), like `BTreeMap`.
#[derive(Clone, PartialEq)]
pub struct SortedMap<K, V>(Vec<(K, V)>);

impl<K: fmt::Debug, V: fmt::Debug> fmt::Debug for SortedMap<K, V> {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.debug_map().entries(self.0.iter().map(|(k, v)| (k, v))).finish()
    }
}

impl<K, V> Default for SortedMap<K, V> {
    fn default() -> Self {
        SortedMap(Vec::new())
    }
}

impl<K: Ord, V> SortedMap<K, V> {
    pub fn new() -> Self {
        SortedMap(Vec::new())
    }

    fn find<Q: Ord + ?Sized>(&self, k: &Q) -> Result<usize, usize>
    where
        K: Borrow<Q>,
    {
        self.0.binary_search_by(|(e, _)| e.borrow().cmp(k))
    }

    pub fn get<Q: Ord + ?Sized>(&self, k: &Q) -> Option<&V>
    where
        K: Borrow<Q>,
    {
        self.find(k).ok().map(|i| &self.0[i].1)
    }

    pub fn contains_key<Q: Ord + ?Sized>(&self, k: &Q) -> bool
    where
        K: Borrow<Q>,
    {
        self.find(k).is_ok()
    }

    /// Sets `k` to `v`; the old value, if `k` was there.
    pub fn insert(&mut self, k: K, v: V) -> Option<V> {
        match self.find(&k) {
            Ok(i) => Some(std::mem::replace(&mut self.0[i].1, v)),
            Err(i) => {
                self.0.insert(i, (k, v));
                None
            }
        }
    }

    /// The value of `k`, set to `v` first if `k` was not there
    /// (`BTreeMap`'s `entry(k).or_insert(v)`).
    pub fn or_insert(&mut self, k: K, v: V) -> &mut V {
        let i = match self.find(&k) {
            Ok(i) => i,
            Err(i) => {
                self.0.insert(i, (k, v));
                i
            }
        };
        &mut self.0[i].1
    }

    pub fn clear(&mut self) {
        self.0.clear();
    }

    pub fn len(&self) -> usize {
        self.0.len()
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The pairs in key order.
    pub fn iter(&self) -> impl Iterator<Item = (&K, &V)> {
        self.into_iter()
    }

    pub fn keys(&self) -> impl Iterator<Item = &K> {
        self.0.iter().map(|(k, _)| k)
    }

    pub fn values(&self) -> impl Iterator<Item = &V> {
        self.0.iter().map(|(_, v)| v)
    }
}

impl<'a, K: Ord, V> IntoIterator for &'a SortedMap<K, V> {
    type Item = (&'a K, &'a V);
    type IntoIter = std::iter::Map<std::slice::Iter<'a, (K, V)>, fn(&'a (K, V)) -> (&'a K, &'a V)>;

    fn into_iter(self) -> Self::IntoIter {
        self.0.iter().map(|(k, v)| (k, v))
    }
}

/// As `BTreeMap`: a later pair with the same key replaces the earlier one.
/// Sorts once (`n log n`) rather than inserting one by one (`n²`).
impl<K: Ord, V> FromIterator<(K, V)> for SortedMap<K, V> {
    fn from_iter<I: IntoIterator<Item = (K, V)>>(iter: I) -> Self {
        let mut v: Vec<(usize, (K, V))> = iter.into_iter().enumerate().collect();
        crate::order::sort_by_less(&mut v, |a, b| (&a.1 .0, a.0) < (&b.1 .0, b.0));
        let mut out: Vec<(K, V)> = Vec::with_capacity(v.len());
        for (_, (k, val)) in v {
            match out.last_mut() {
                // Same key, later pair (the sort kept their order): it wins.
                Some(last) if last.0 == k => last.1 = val,
                _ => out.push((k, val)),
            }
        }
        SortedMap(out)
    }
}

impl<K: Serialize, V: Serialize> Serialize for SortedMap<K, V> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            m.serialize_entry(k, v)?;
        }
        m.end()
    }
}

impl<'de, K: Ord + Deserialize<'de>, V: Deserialize<'de>> Deserialize<'de> for SortedMap<K, V> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct MapVisitor<K, V>(std::marker::PhantomData<(K, V)>);
        impl<'de, K: Ord + Deserialize<'de>, V: Deserialize<'de>> Visitor<'de> for MapVisitor<K, V> {
            type Value = SortedMap<K, V>;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a map")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut a: A) -> Result<Self::Value, A::Error> {
                let mut m = SortedMap::new();
                while let Some((k, v)) = a.next_entry()? {
                    m.insert(k, v);
                }
                Ok(m)
            }
        }
        d.deserialize_map(MapVisitor(std::marker::PhantomData))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    #[test]
    fn behaves_as_a_btree_map() {
        // The same operations on both, with repeated keys: same answers,
        // same order, same JSON both ways.
        let mut a: SortedMap<String, u64> = SortedMap::new();
        let mut b: BTreeMap<String, u64> = BTreeMap::new();
        let mut seed = 7u64;
        for step in 0..500u64 {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let k = format!("k{}", (seed >> 33) % 37);
            match step % 3 {
                0 => assert_eq!(a.insert(k.clone(), step), b.insert(k.clone(), step)),
                1 => *a.or_insert(k.clone(), 1) += 2,
                _ => assert_eq!(a.get(k.as_str()), b.get(k.as_str())),
            }
            if step % 3 == 1 {
                *b.entry(k.clone()).or_insert(1) += 2;
            }
            assert_eq!(a.contains_key(k.as_str()), b.contains_key(&k));
        }
        assert_eq!(a.len(), b.len());
        assert!(a.iter().eq(b.iter()));
        assert!(a.keys().eq(b.keys()) && a.values().eq(b.values()));
        let json = serde_json::to_string(&a).expect("json");
        assert_eq!(json, serde_json::to_string(&b).expect("json"));
        let back: SortedMap<String, u64> = serde_json::from_str(&json).expect("back");
        assert_eq!(back, a);
        let pairs = [(3, 1), (1, 2), (3, 4), (0, 9), (3, 7), (1, 1), (8, 0)];
        let collected: SortedMap<u32, u32> = pairs.into_iter().collect();
        let want: BTreeMap<u32, u32> = pairs.into_iter().collect();
        assert!(collected.iter().eq(want.iter()));
        assert_eq!(format!("{collected:?}"), format!("{want:?}"));
        let many: Vec<(u32, u32)> = (0..5000u32).map(|i| ((i * 7919) % 1000, i)).collect();
        let m: SortedMap<u32, u32> = many.iter().copied().collect();
        let want: BTreeMap<u32, u32> = many.iter().copied().collect();
        assert!(m.iter().eq(want.iter()));
        a.clear();
        assert!(a.is_empty());
    }
}
