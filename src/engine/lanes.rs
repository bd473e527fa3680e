//! Numbers side by side, one per beam, so that the beam kernel (model.md §2) is written once,
//! generic in its number type [`Lane`]: `f64` is the scalar kernel of `engine::beam`, and
//! [`F4`] runs it on four beams at a time in one AVX register.
//!
//! Every lane goes through the same IEEE operations in the same order as the scalar case (there is
//! no fused multiply–add: Rust never contracts `a * b + c`, and `F4` uses none), so a lane's result
//! depends neither on the lane type nor on its neighbours: the vector pass and the scalar calls
//! give the same bits. The products and sums keep the order of nalgebra's `Vector3`/`Matrix3`
//! operations, which the kernel used before it had lanes (the tests below compare bits).

use std::ops::{Add, Div, Mul, Neg, Sub};

use super::math::{Mat3, Vec3};

/// A number per lane.
pub trait Lane:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Div<Output = Self> + Neg<Output = Self>
{
    const WIDTH: usize;
    fn splat(v: f64) -> Self;
    /// Lane `l` is `f(l)`.
    fn from_fn(f: impl FnMut(usize) -> f64) -> Self;
    fn get(self, l: usize) -> f64;
    fn set(&mut self, l: usize, v: f64);
    fn sqrt(self) -> Self;
    /// The larger of the two, lane by lane (`f64::max` for numbers that are not NaN).
    fn max(self, o: Self) -> Self;
    /// Bit `l` set where lane `l` of `self` is greater than that of `o` (clear where either is
    /// NaN), as the scalar `>`.
    fn gt_mask(self, o: Self) -> u32;
    /// Bit `l` set where lane `l` of `self` is at most that of `o` (clear where either is NaN).
    fn le_mask(self, o: Self) -> u32;
    /// Bit `l` set where lane `l` of `self` is at least that of `o` (clear where either is NaN).
    fn ge_mask(self, o: Self) -> u32;
    /// Lane by lane, `then` where `self` is at least `o` and `other` elsewhere (NaN included).
    fn select_ge(self, o: Self, then: Self, other: Self) -> Self;
    /// Every lane's bit.
    const ALL: u32 = (1 << Self::WIDTH) - 1;
}

impl Lane for f64 {
    const WIDTH: usize = 1;
    #[inline(always)]
    fn splat(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        f(0)
    }
    #[inline(always)]
    fn get(self, _: usize) -> f64 {
        self
    }
    #[inline(always)]
    fn set(&mut self, _: usize, v: f64) {
        *self = v;
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        f64::max(self, o)
    }
    #[inline(always)]
    fn gt_mask(self, o: Self) -> u32 {
        (self > o) as u32
    }
    #[inline(always)]
    fn le_mask(self, o: Self) -> u32 {
        (self <= o) as u32
    }
    #[inline(always)]
    fn ge_mask(self, o: Self) -> u32 {
        (self >= o) as u32
    }
    #[inline(always)]
    fn select_ge(self, o: Self, then: Self, other: Self) -> Self {
        if self >= o { then } else { other }
    }
}

#[cfg(target_arch = "x86_64")]
pub(crate) use avx::F4;

#[cfg(target_arch = "x86_64")]
mod avx {
    use std::arch::x86_64::*;
    use std::ops::{Add, Div, Mul, Neg, Sub};

    use super::Lane;

    /// Four f64 in one AVX register.
    ///
    /// Only code that runs after `is_x86_feature_detected!("avx")` (in practice: inlined into a
    /// `#[target_feature(enable = "avx2")]` function called after that check) may create one:
    /// the operations below use AVX instructions without checking again. That is why the type is
    /// crate-private: its one user is the beam pass, behind that check.
    #[derive(Clone, Copy, Debug)]
    pub struct F4(__m256d);

    impl F4 {
        #[inline(always)]
        fn to_array(self) -> [f64; 4] {
            let mut a = [0.0; 4];
            // SAFETY: AVX is present (type invariant); `a` has room for four f64.
            unsafe { _mm256_storeu_pd(a.as_mut_ptr(), self.0) };
            a
        }
    }

    macro_rules! avx_ops {
        ($($trait:ident $method:ident $intrinsic:ident),*) => {$(
            impl $trait for F4 {
                type Output = Self;
                #[inline(always)]
                fn $method(self, o: Self) -> Self {
                    // SAFETY: AVX is present (type invariant).
                    Self(unsafe { $intrinsic(self.0, o.0) })
                }
            }
        )*};
    }
    avx_ops!(Add add _mm256_add_pd, Sub sub _mm256_sub_pd, Mul mul _mm256_mul_pd, Div div _mm256_div_pd);

    impl Neg for F4 {
        type Output = Self;
        #[inline(always)]
        fn neg(self) -> Self {
            // Flipping the sign bit is what scalar negation does, for zeros and NaN too.
            // SAFETY: AVX is present (type invariant).
            Self(unsafe { _mm256_xor_pd(self.0, _mm256_set1_pd(-0.0)) })
        }
    }

    impl Lane for F4 {
        const WIDTH: usize = 4;
        #[inline(always)]
        fn splat(v: f64) -> Self {
            // SAFETY: AVX is present (type invariant).
            Self(unsafe { _mm256_set1_pd(v) })
        }
        #[inline(always)]
        fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
            let (a, b, c, d) = (f(0), f(1), f(2), f(3));
            // SAFETY: AVX is present (type invariant).
            Self(unsafe { _mm256_setr_pd(a, b, c, d) })
        }
        #[inline(always)]
        fn get(self, l: usize) -> f64 {
            self.to_array()[l]
        }
        #[inline(always)]
        fn set(&mut self, l: usize, v: f64) {
            let mut a = self.to_array();
            a[l] = v;
            // SAFETY: AVX is present (type invariant); `a` holds four f64.
            self.0 = unsafe { _mm256_loadu_pd(a.as_ptr()) };
        }
        #[inline(always)]
        fn sqrt(self) -> Self {
            // SAFETY: AVX is present (type invariant).
            Self(unsafe { _mm256_sqrt_pd(self.0) })
        }
        #[inline(always)]
        fn max(self, o: Self) -> Self {
            // vmaxpd returns its second operand when either is NaN; the kernel takes max of θ²
            // and of ε against 0, never NaN in an intact beam (a NaN state stops the run).
            // SAFETY: AVX is present (type invariant).
            Self(unsafe { _mm256_max_pd(self.0, o.0) })
        }
        // Ordered, quiet comparisons: false where either lane is NaN, as the scalar operators.
        #[inline(always)]
        fn gt_mask(self, o: Self) -> u32 {
            // SAFETY: AVX is present (type invariant).
            unsafe { _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(self.0, o.0)) as u32 }
        }
        #[inline(always)]
        fn le_mask(self, o: Self) -> u32 {
            // SAFETY: AVX is present (type invariant).
            unsafe { _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LE_OQ>(self.0, o.0)) as u32 }
        }
        #[inline(always)]
        fn ge_mask(self, o: Self) -> u32 {
            // SAFETY: AVX is present (type invariant).
            unsafe { _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GE_OQ>(self.0, o.0)) as u32 }
        }
        #[inline(always)]
        fn select_ge(self, o: Self, then: Self, other: Self) -> Self {
            // SAFETY: AVX is present (type invariant).
            Self(unsafe { _mm256_blendv_pd(other.0, then.0, _mm256_cmp_pd::<_CMP_GE_OQ>(self.0, o.0)) })
        }
    }
}

/// A 3-vector per lane, stored by component.
#[derive(Clone, Copy, Debug)]
pub struct V3<L> {
    pub x: L,
    pub y: L,
    pub z: L,
}

impl<L: Lane> V3<L> {
    /// Lane `l` is `f(l)`.
    #[inline(always)]
    pub fn gather(mut f: impl FnMut(usize) -> Vec3) -> Self {
        let mut v = [Vec3::zeros(); 4];
        for (l, v) in v.iter_mut().enumerate().take(L::WIDTH) {
            *v = f(l);
        }
        Self { x: L::from_fn(|l| v[l].x), y: L::from_fn(|l| v[l].y), z: L::from_fn(|l| v[l].z) }
    }

    #[inline(always)]
    pub fn lane(&self, l: usize) -> Vec3 {
        Vec3::new(self.x.get(l), self.y.get(l), self.z.get(l))
    }

    #[inline(always)]
    pub fn set_lane(&mut self, l: usize, v: Vec3) {
        self.x.set(l, v.x);
        self.y.set(l, v.y);
        self.z.set(l, v.z);
    }

    /// (x·x' + y·y') + z·z', nalgebra's order.
    #[inline(always)]
    pub fn dot(&self, o: &Self) -> L {
        self.x * o.x + self.y * o.y + self.z * o.z
    }

    #[inline(always)]
    pub fn norm_squared(&self) -> L {
        self.dot(self)
    }

    #[inline(always)]
    pub fn cross(&self, o: &Self) -> Self {
        Self { x: self.y * o.z - self.z * o.y, y: self.z * o.x - self.x * o.z, z: self.x * o.y - self.y * o.x }
    }

    /// Each lane's vector times that lane's number.
    #[inline(always)]
    pub fn scale(&self, s: L) -> Self {
        Self { x: self.x * s, y: self.y * s, z: self.z * s }
    }
}

impl<L: Lane> Add for V3<L> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        Self { x: self.x + o.x, y: self.y + o.y, z: self.z + o.z }
    }
}

impl<L: Lane> Sub for V3<L> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        Self { x: self.x - o.x, y: self.y - o.y, z: self.z - o.z }
    }
}

/// A 3×3 matrix per lane, `m[row][column]`.
#[derive(Clone, Copy, Debug)]
pub struct M3<L> {
    pub m: [[L; 3]; 3],
}

impl<L: Lane> M3<L> {
    /// Lane `l` is `f(l)`.
    #[inline(always)]
    pub fn gather(mut f: impl FnMut(usize) -> Mat3) -> Self {
        let mut a = [Mat3::zeros(); 4];
        for (l, a) in a.iter_mut().enumerate().take(L::WIDTH) {
            *a = f(l);
        }
        // Spelled out rather than `std::array::from_fn`, which is only `#[inline]`: once the
        // inliner gives up on it, its closures lose AVX and every lane insert becomes a call.
        let e = |r: usize, c: usize| L::from_fn(|l| a[l][(r, c)]);
        Self { m: [[e(0, 0), e(0, 1), e(0, 2)], [e(1, 0), e(1, 1), e(1, 2)], [e(2, 0), e(2, 1), e(2, 2)]] }
    }

    /// M·v row by row, ((m_r0·v_x + m_r1·v_y) + m_r2·v_z): the order of nalgebra's gemv, which adds
    /// the columns one after the other.
    #[inline(always)]
    pub fn mul_vec(&self, v: &V3<L>) -> V3<L> {
        let row = |r: usize| self.m[r][0] * v.x + self.m[r][1] * v.y + self.m[r][2] * v.z;
        V3 { x: row(0), y: row(1), z: row(2) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inputs() -> ([Vec3; 4], [Vec3; 4], [Mat3; 4]) {
        let a = std::array::from_fn(|l| Vec3::new(0.1 + l as f64, -0.37 / (1.0 + l as f64), 1.0 / 3.0));
        let b = std::array::from_fn(|l| Vec3::new(-2.0 / 7.0, 0.91 * l as f64, 1e-3 + 0.3 * l as f64));
        let m = std::array::from_fn(|l| {
            Mat3::from_fn(|r, c| ((r * 3 + c + l) as f64 * 0.731).sin() + 1.0 / (1.0 + (r + 2 * c) as f64))
        });
        (a, b, m)
    }

    fn bits(v: Vec3) -> [u64; 3] {
        [v.x.to_bits(), v.y.to_bits(), v.z.to_bits()]
    }

    /// Lane type `L` against nalgebra, bit for bit, on lane `l`.
    fn check<L: Lane>() {
        let (a, b, m) = inputs();
        let (va, vb, mm) = (V3::<L>::gather(|l| a[l]), V3::<L>::gather(|l| b[l]), M3::<L>::gather(|l| m[l]));
        for l in 0..L::WIDTH {
            assert_eq!(va.dot(&vb).get(l).to_bits(), a[l].dot(&b[l]).to_bits());
            assert_eq!(va.norm_squared().get(l).to_bits(), a[l].norm_squared().to_bits());
            assert_eq!(bits(va.cross(&vb).lane(l)), bits(a[l].cross(&b[l])));
            assert_eq!(bits(mm.mul_vec(&va).lane(l)), bits(m[l] * a[l]));
            assert_eq!(bits((va - vb).scale(va.dot(&vb)).lane(l)), bits((a[l] - b[l]) * a[l].dot(&b[l])));
            assert_eq!(va.x.sqrt().get(l).to_bits(), a[l].x.sqrt().to_bits());
            let bit = |m: u32| (m >> l) & 1 == 1;
            assert_eq!(bit(va.x.gt_mask(vb.y)), a[l].x > b[l].y);
            assert_eq!(bit(va.x.le_mask(vb.y)), a[l].x <= b[l].y);
            assert!(bit(va.x.ge_mask(va.x)));
            // NaN compares false both ways, as the scalar operators do.
            let nan = L::splat(f64::NAN);
            assert!(!bit(nan.gt_mask(va.x)) && !bit(va.x.le_mask(nan)) && !bit(nan.ge_mask(nan)));
        }
    }

    /// The lane operations give nalgebra's bits, lane by lane, for the scalar and the AVX lanes
    /// (the kernel's results before and after lanes, and on either path, are the same numbers).
    #[test]
    fn lanes_match_nalgebra_bitwise() {
        check::<f64>();
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx") {
            check::<F4>();
        }
    }
}
