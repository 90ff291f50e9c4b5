//! Disjoint sets over `0..n`: the connected pieces of meshes, point graphs
//! and occupied grid cells (one structure for what six loops each wrote).

/// Disjoint sets over `0..n`, each named by its smallest member (a union
/// links the larger root under the smaller, so the names do not depend on
/// the order of the unions); `find` halves the paths it walks.
#[derive(Clone, Debug)]
pub struct UnionFind {
    parent: Vec<u32>,
}

impl UnionFind {
    /// `n` singletons. Panics when `n` exceeds `u32::MAX`.
    pub fn new(n: usize) -> UnionFind {
        assert!(n <= u32::MAX as usize, "{n} elements");
        UnionFind {
            parent: (0..n as u32).collect(),
        }
    }

    /// The name (smallest member) of `i`'s set.
    pub fn find(&mut self, i: usize) -> usize {
        let p = &mut self.parent;
        let mut i = i as u32;
        while p[i as usize] != i {
            p[i as usize] = p[p[i as usize] as usize];
            i = p[i as usize];
        }
        i as usize
    }

    /// Joins the sets of `a` and `b`; whether they were apart.
    pub fn union(&mut self, a: usize, b: usize) -> bool {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra == rb {
            return false;
        }
        self.parent[ra.max(rb)] = ra.min(rb) as u32;
        true
    }

    /// The name of every element's set, in element order.
    pub fn names(&mut self) -> Vec<u32> {
        (0..self.parent.len())
            .map(|i| self.find(i) as u32)
            .collect()
    }

    /// How many sets there are.
    pub fn count(&mut self) -> usize {
        (0..self.parent.len())
            .filter(|&i| self.find(i) == i)
            .count()
    }
}

#[cfg(test)]
mod tests {
    use super::UnionFind;

    #[test]
    fn sets_are_named_by_their_smallest_member() {
        let mut u = UnionFind::new(7);
        assert!(u.union(5, 3));
        assert!(u.union(6, 5));
        assert!(!u.union(3, 6));
        assert!(u.union(1, 4));
        assert_eq!(u.names(), vec![0, 1, 2, 3, 1, 3, 3]);
        assert_eq!(u.count(), 4);
        // the order of the unions does not change the names
        let mut v = UnionFind::new(7);
        v.union(4, 1);
        v.union(3, 6);
        v.union(6, 5);
        assert_eq!(v.names(), u.names());
    }
}
