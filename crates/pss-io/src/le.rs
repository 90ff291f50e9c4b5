//! Little-endian buffers on any host: glTF's binary buffers (and the
//! spool files they are assembled from) are little-endian by the
//! specification; the writers hand their arrays through [`to_le`], a
//! borrow on little-endian hosts and a byte-swapped copy on big-endian ones.

use std::borrow::Cow;

/// Types made of scalars of one size: `SCALAR` bytes each, swapped as a
/// unit on a big-endian host.
pub trait LeScalars: bytemuck::Pod {
    const SCALAR: usize;
}

macro_rules! scalars {
    ($($t:ty => $n:expr),*) => {$(
        impl LeScalars for $t { const SCALAR: usize = $n; }
        impl LeScalars for [$t; 2] { const SCALAR: usize = $n; }
        impl LeScalars for [$t; 3] { const SCALAR: usize = $n; }
        impl LeScalars for [$t; 4] { const SCALAR: usize = $n; }
    )*};
}
scalars!(f32 => 4, u32 => 4, i32 => 4, u16 => 2, i16 => 2, u8 => 1, i8 => 1);

/// Reverses the bytes of every scalar of `v` in place (little <-> big
/// endian).
pub fn swap_scalars<T: LeScalars>(v: &mut [T]) {
    let s = T::SCALAR;
    if s > 1 {
        for chunk in bytemuck::cast_slice_mut::<T, u8>(v).chunks_exact_mut(s) {
            chunk.reverse();
        }
    }
}

/// `v` with its scalars in little-endian byte order.
pub fn to_le<T: LeScalars>(v: &[T]) -> Cow<'_, [T]> {
    if cfg!(target_endian = "little") {
        Cow::Borrowed(v)
    } else {
        let mut w = v.to_vec();
        swap_scalars(&mut w);
        Cow::Owned(w)
    }
}

/// `v`, read as little-endian bytes, in the host's order (in place).
pub fn from_le<T: LeScalars>(v: &mut [T]) {
    if cfg!(target_endian = "big") {
        swap_scalars(v);
    }
}

/// `v`'s bytes, little-endian.
pub fn le_bytes<T: LeScalars>(v: &[T]) -> Cow<'_, [u8]> {
    match to_le(v) {
        Cow::Borrowed(b) => Cow::Borrowed(bytemuck::cast_slice(b)),
        Cow::Owned(o) => Cow::Owned(bytemuck::cast_slice(&o).to_vec()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scalars_swap_as_units_and_le_bytes_are_the_values_little_endian() {
        let mut v = [[1.5f32, -2.0, 3.25], [0.0, 1e-3, 7.0]];
        let want: Vec<u8> = v.iter().flatten().flat_map(|x| x.to_le_bytes()).collect();
        assert_eq!(&*le_bytes(&v), &want[..]);
        let mut s = [0x0102u16, 0xa0b0];
        swap_scalars(&mut s);
        assert_eq!(s, [0x0201, 0xb0a0]);
        let orig = v;
        swap_scalars(&mut v);
        assert_ne!(v, orig);
        swap_scalars(&mut v);
        assert_eq!(v, orig);
        let idx = [1u32, 0x01020304];
        let b: Vec<u8> = idx.iter().flat_map(|x| x.to_le_bytes()).collect();
        assert_eq!(&*le_bytes(&idx), &b[..]);
    }
}
