//! Four f32 lanes for the solver's edge loop: a pixel's edges four at a time. [`Vec4`] is the
//! lane type (SSE2 on x86_64, SIMD128 in wasm, plain arrays elsewhere); this module adds what
//! glam lacks: a
//! lane-wise square root in one instruction, and the transposes between four [`Vec3A`] (one
//! per edge) and three lane vectors (x, y, z of the four edges). Every operation is IEEE
//! single precision on every target, so the results do not depend on which path is compiled.

use glam::{Vec3A, Vec4};

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

#[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
use std::arch::wasm32::{f32x4_splat, f32x4_sqrt, i32x4_shuffle, v128};

/// √v per lane (correctly rounded, as f32::sqrt).
#[inline(always)]
#[allow(unused_unsafe)] // SSE2 is always there on x86_64; older compilers still want `unsafe`.
pub fn sqrt(v: Vec4) -> Vec4 {
    #[cfg(target_arch = "x86_64")]
    {
        unsafe { _mm_sqrt_ps(v.into()).into() }
    }
    #[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
    {
        f32x4_sqrt(v.into()).into()
    }
    #[cfg(not(any(target_arch = "x86_64", all(target_arch = "wasm32", target_feature = "simd128"))))]
    {
        portable::sqrt(v)
    }
}

/// The x, y and z of four vectors as three lane vectors: the first three rows of
/// [`transpose4`] of their registers (the w lanes land in the fourth, which is dropped).
#[inline(always)]
pub fn transpose(a: Vec3A, b: Vec3A, c: Vec3A, d: Vec3A) -> [Vec4; 3] {
    #[cfg(any(target_arch = "x86_64", all(target_arch = "wasm32", target_feature = "simd128")))]
    {
        #[cfg(target_arch = "x86_64")]
        let raw = |v: Vec3A| Vec4::from(__m128::from(v));
        #[cfg(target_arch = "wasm32")]
        let raw = |v: Vec3A| Vec4::from(v128::from(v));
        let [x, y, z, _] = transpose4(raw(a), raw(b), raw(c), raw(d));
        [x, y, z]
    }
    #[cfg(not(any(target_arch = "x86_64", all(target_arch = "wasm32", target_feature = "simd128"))))]
    {
        portable::transpose(a, b, c, d)
    }
}

/// A 4×4 transpose: lane l of the c-th result is lane c of the l-th input (its own inverse).
#[inline(always)]
#[allow(unused_unsafe)]
pub fn transpose4(a: Vec4, b: Vec4, c: Vec4, d: Vec4) -> [Vec4; 4] {
    #[cfg(target_arch = "x86_64")]
    {
        unsafe {
            let (a, b, c, d): (__m128, __m128, __m128, __m128) = (a.into(), b.into(), c.into(), d.into());
            let ab_lo = _mm_unpacklo_ps(a, b); // a0 b0 a1 b1
            let cd_lo = _mm_unpacklo_ps(c, d); // c0 d0 c1 d1
            let ab_hi = _mm_unpackhi_ps(a, b); // a2 b2 a3 b3
            let cd_hi = _mm_unpackhi_ps(c, d); // c2 d2 c3 d3
            [
                _mm_movelh_ps(ab_lo, cd_lo).into(),
                _mm_movehl_ps(cd_lo, ab_lo).into(),
                _mm_movelh_ps(ab_hi, cd_hi).into(),
                _mm_movehl_ps(cd_hi, ab_hi).into(),
            ]
        }
    }
    #[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
    {
        let (a, b, c, d): (v128, v128, v128, v128) = (a.into(), b.into(), c.into(), d.into());
        let ab_lo = i32x4_shuffle::<0, 4, 1, 5>(a, b);
        let cd_lo = i32x4_shuffle::<0, 4, 1, 5>(c, d);
        let ab_hi = i32x4_shuffle::<2, 6, 3, 7>(a, b);
        let cd_hi = i32x4_shuffle::<2, 6, 3, 7>(c, d);
        [
            i32x4_shuffle::<0, 1, 4, 5>(ab_lo, cd_lo).into(),
            i32x4_shuffle::<2, 3, 6, 7>(ab_lo, cd_lo).into(),
            i32x4_shuffle::<0, 1, 4, 5>(ab_hi, cd_hi).into(),
            i32x4_shuffle::<2, 3, 6, 7>(ab_hi, cd_hi).into(),
        ]
    }
    #[cfg(not(any(target_arch = "x86_64", all(target_arch = "wasm32", target_feature = "simd128"))))]
    {
        portable::transpose4(a, b, c, d)
    }
}

/// The inverse of [`transpose`]: lane l of x, y, z as the l-th vector.
#[inline(always)]
#[allow(unused_unsafe)]
pub fn untranspose(x: Vec4, y: Vec4, z: Vec4) -> [Vec3A; 4] {
    #[cfg(target_arch = "x86_64")]
    {
        unsafe {
            let (x, y, z): (__m128, __m128, __m128) = (x.into(), y.into(), z.into());
            let zero = _mm_setzero_ps();
            let xy_lo = _mm_unpacklo_ps(x, y); // x0 y0 x1 y1
            let xy_hi = _mm_unpackhi_ps(x, y); // x2 y2 x3 y3
            let z_lo = _mm_unpacklo_ps(z, zero); // z0 0 z1 0
            let z_hi = _mm_unpackhi_ps(z, zero); // z2 0 z3 0
            [
                _mm_movelh_ps(xy_lo, z_lo).into(),
                _mm_movehl_ps(z_lo, xy_lo).into(),
                _mm_movelh_ps(xy_hi, z_hi).into(),
                _mm_movehl_ps(z_hi, xy_hi).into(),
            ]
        }
    }
    #[cfg(all(target_arch = "wasm32", target_feature = "simd128"))]
    {
        let (x, y, z): (v128, v128, v128) = (x.into(), y.into(), z.into());
        let zero = f32x4_splat(0.0);
        let xy_lo = i32x4_shuffle::<0, 4, 1, 5>(x, y); // x0 y0 x1 y1
        let xy_hi = i32x4_shuffle::<2, 6, 3, 7>(x, y); // x2 y2 x3 y3
        let z_lo = i32x4_shuffle::<0, 4, 1, 5>(z, zero); // z0 0 z1 0
        let z_hi = i32x4_shuffle::<2, 6, 3, 7>(z, zero); // z2 0 z3 0
        [
            i32x4_shuffle::<0, 1, 4, 5>(xy_lo, z_lo).into(),
            i32x4_shuffle::<2, 3, 6, 7>(xy_lo, z_lo).into(),
            i32x4_shuffle::<0, 1, 4, 5>(xy_hi, z_hi).into(),
            i32x4_shuffle::<2, 3, 6, 7>(xy_hi, z_hi).into(),
        ]
    }
    #[cfg(not(any(target_arch = "x86_64", all(target_arch = "wasm32", target_feature = "simd128"))))]
    {
        portable::untranspose(x, y, z)
    }
}

/// The same operations without SSE or SIMD128 (tested against the vector path where there is one).
#[cfg_attr(any(target_arch = "x86_64", all(target_arch = "wasm32", target_feature = "simd128")), allow(dead_code))]
mod portable {
    use glam::{Vec3A, Vec4};

    #[inline(always)]
    pub fn sqrt(v: Vec4) -> Vec4 {
        v.sqrt()
    }

    #[inline(always)]
    pub fn transpose(a: Vec3A, b: Vec3A, c: Vec3A, d: Vec3A) -> [Vec4; 3] {
        [Vec4::new(a.x, b.x, c.x, d.x), Vec4::new(a.y, b.y, c.y, d.y), Vec4::new(a.z, b.z, c.z, d.z)]
    }

    #[inline(always)]
    pub fn transpose4(a: Vec4, b: Vec4, c: Vec4, d: Vec4) -> [Vec4; 4] {
        [
            Vec4::new(a.x, b.x, c.x, d.x),
            Vec4::new(a.y, b.y, c.y, d.y),
            Vec4::new(a.z, b.z, c.z, d.z),
            Vec4::new(a.w, b.w, c.w, d.w),
        ]
    }

    #[inline(always)]
    pub fn untranspose(x: Vec4, y: Vec4, z: Vec4) -> [Vec3A; 4] {
        [Vec3A::new(x.x, y.x, z.x), Vec3A::new(x.y, y.y, z.y), Vec3A::new(x.z, y.z, z.z), Vec3A::new(x.w, y.w, z.w)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transposes_invert_each_other_and_sqrt_is_per_lane() {
        let v = [
            Vec3A::new(1.0, 2.0, 3.0),
            Vec3A::new(4.0, 5.0, 6.0),
            Vec3A::new(7.0, 8.0, 9.0),
            Vec3A::new(10.0, 11.0, 12.0),
        ];
        let [x, y, z] = transpose(v[0], v[1], v[2], v[3]);
        assert_eq!(x, Vec4::new(1.0, 4.0, 7.0, 10.0));
        assert_eq!(y, Vec4::new(2.0, 5.0, 8.0, 11.0));
        assert_eq!(z, Vec4::new(3.0, 6.0, 9.0, 12.0));
        assert_eq!(untranspose(x, y, z), v);
        let s = sqrt(Vec4::new(4.0, 9.0, 2.0, 0.0));
        assert_eq!(s, Vec4::new(2.0, 3.0, 2f32.sqrt(), 0.0));
        // The portable path gives the same lanes, bit for bit.
        assert_eq!(portable::transpose(v[0], v[1], v[2], v[3]), [x, y, z]);
        assert_eq!(portable::untranspose(x, y, z), v);
        let rows = [
            Vec4::new(1.0, 2.0, 3.0, 4.0),
            Vec4::new(5.0, 6.0, 7.0, 8.0),
            Vec4::new(9.0, 10.0, 11.0, 12.0),
            Vec4::new(13.0, 14.0, 15.0, 16.0),
        ];
        let cols = transpose4(rows[0], rows[1], rows[2], rows[3]);
        assert_eq!(cols[1], Vec4::new(2.0, 6.0, 10.0, 14.0));
        assert_eq!(cols[3], Vec4::new(4.0, 8.0, 12.0, 16.0));
        assert_eq!(transpose4(cols[0], cols[1], cols[2], cols[3]), rows);
        assert_eq!(portable::transpose4(rows[0], rows[1], rows[2], rows[3]), cols);
        let odd = Vec4::new(1e-12, 3.0, 1e30, 0.7);
        assert_eq!(portable::sqrt(odd).to_array().map(f32::to_bits), sqrt(odd).to_array().map(f32::to_bits));
    }
}
