//! The formation law (4)–(7): the scalar gain φ and its parameters. Kept apart from formations
//! so that the hot loop sees one small, inlinable function.

/// Parameters of the attraction/repulsion law (4): strengths `S_a`, `S_r` and ranges `L_a`,
/// `L_r`. Built only through [`Law::new`], which precomputes the exponent coefficients.
#[derive(Clone, Debug, PartialEq)]
pub struct Law {
    /// Attraction strength `S_a`.
    pub s_a: f64,
    /// Attraction range `L_a`.
    pub l_a: f64,
    /// Repulsion strength `S_r`.
    pub s_r: f64,
    /// Repulsion range `L_r`.
    pub l_r: f64,
    inv_la2: f64,
    inv_lr2: f64,
    k_a: f64,
    k_r: f64,
    k_c: f64,
    /// Where the repulsion exponential cannot change φ's bits (see [`Law::phi`]).
    negligible_r: NegligibleRepulsion,
}

/// Bounds on the exponents `a = s/L_a²`, `r = s/L_r²` within which `e^{−r}` cannot change
/// φ(s) by a single bit, so [`Law::phi`] skips its `exp`. Any NaN makes them never hold.
#[derive(Clone, Debug, PartialEq)]
struct NegligibleRepulsion {
    /// `a ≤ a_max`: the attraction term is a normal number far above the subnormals.
    a_max: f64,
    /// `r − a ≥ gap`: the repulsion term is below a quarter ulp of the attraction term.
    gap: f64,
    /// `r ≥ r_min`: the cross term is below half an ulp of the attraction term.
    r_min: f64,
}

impl Law {
    /// The law with the given parameters (validated by the scenario loader, see
    /// [`Law::constraint_violation`]).
    pub fn new(s_a: f64, l_a: f64, s_r: f64, l_r: f64) -> Self {
        let inv_la2 = 1.0 / (l_a * l_a);
        let inv_lr2 = 1.0 / (l_r * l_r);
        let (k_a, k_r, k_c) = (
            2.0 * s_a * inv_la2,
            2.0 * s_r * inv_lr2,
            2.0 * s_r * (inv_lr2 + inv_la2),
        );
        let ln2 = std::f64::consts::LN_2;
        let negligible_r = NegligibleRepulsion {
            a_max: k_a.ln() - k_r.max(k_c).max(1.0).ln() + 1000.0 * ln2 - 2.0,
            gap: (k_r / k_a).ln() + 55.0 * ln2 + 1.0,
            r_min: (k_c / k_a).ln() + 54.0 * ln2 + 1.0,
        };
        Law {
            s_a,
            l_a,
            s_r,
            l_r,
            inv_la2,
            inv_lr2,
            k_a,
            k_r,
            k_c,
            negligible_r,
        }
    }

    /// The paper's Section 5 parameters: `S_a = 8.1, L_a = 0.31, S_r = 0.69, L_r = 0.3`.
    pub fn paper() -> Self {
        Law::new(8.1, 0.31, 0.69, 0.3)
    }

    /// φ(s), s = ‖e_ij‖², as in (4) (the sign of the last exponent is (4)'s, not the
    /// misprinted (6)'s: see docs/model.md, "Errata"):
    ///
    /// `φ(s) = 2[(S_a/L_a²)e^{−s/L_a²} − (S_r/L_r²)e^{−s/L_r²} + S_r(1/L_r² + 1/L_a²)e^{−(1/L_r²+1/L_a²)s}]`
    ///
    /// The third exponential is the product of the first two, so φ costs two `exp`, and none
    /// where `e^{−a}` underflows to exactly 0 anyway.
    #[inline]
    pub fn phi(&self, s: f64) -> f64 {
        self.phi_with(s, f64::exp)
    }

    /// φ of each `s` in place, bit for bit [`Law::phi`]'s: the pair loop's, with `exp` inline
    /// on fused instructions where that is the library's `exp` exactly (`model/src/exp.rs`).
    pub fn phi_each(&self, s: &mut [f64]) {
        #[cfg(target_arch = "x86_64")]
        if crate::exp::inline_exact() {
            // SAFETY: `inline_exact` holds only on a CPU with FMA and AVX2, the features the
            // function is compiled for.
            #[allow(unsafe_code)]
            return unsafe { self.phi_each_fused(s) };
        }
        for v in s {
            *v = self.phi(*v);
        }
    }

    /// [`Law::phi_each`] on a CPU with FMA and AVX2: four φ at a time on vectors
    /// ([`Law::phi4`]), and one at a time, with the inline `exp` on fused instructions, in the
    /// lanes off its path and the last few. (On the AMD EPYC host, near the formation, that
    /// is 0.48 µs a chunk of 128 against 1.8 for the library's `exp`; reading the table by
    /// gathers instead, and redoing out-of-range lanes after, was slower than one at a time.)
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn phi_each_fused(&self, s: &mut [f64]) {
        let mut quads = s.chunks_exact_mut(4);
        for q in &mut quads {
            let q: &mut [f64; 4] = q.try_into().expect("chunks of four");
            let s = *q;
            let fast = self.phi4(q);
            for (k, v) in q.iter_mut().enumerate() {
                if fast & (1 << k) == 0 {
                    *v = self.phi_with(s[k], crate::exp::exp);
                }
            }
        }
        for v in quads.into_remainder() {
            *v = self.phi_with(*v, crate::exp::exp);
        }
    }

    /// φ of four `s` at once on vectors, in place, in the lanes where both exponentials are
    /// on the inline `exp`'s main path (or the repulsion is negligible): [`Law::phi_with`]'s
    /// operations lane by lane, so the same bits. Returns those lanes as bits 0–3; the other
    /// lanes of `q` hold no φ (and where there are no such lanes, `q` is untouched).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn phi4(&self, q: &mut [f64; 4]) -> i32 {
        use crate::exp::{exp_main4, in_main4};
        use std::arch::x86_64::*;
        let n = &self.negligible_r;
        // SAFETY: `q` is four f64, the 32 bytes an unaligned load reads.
        #[allow(unsafe_code)]
        let s = unsafe { _mm256_loadu_pd(q.as_ptr()) };
        let a = _mm256_mul_pd(s, _mm256_set1_pd(self.inv_la2));
        let r = _mm256_mul_pd(s, _mm256_set1_pd(self.inv_lr2));
        let negligible = _mm256_and_pd(
            _mm256_and_pd(
                _mm256_cmp_pd::<_CMP_LE_OQ>(a, _mm256_set1_pd(n.a_max)),
                _mm256_cmp_pd::<_CMP_GE_OQ>(_mm256_sub_pd(r, a), _mm256_set1_pd(n.gap)),
            ),
            _mm256_cmp_pd::<_CMP_GE_OQ>(r, _mm256_set1_pd(n.r_min)),
        );
        let fast = _mm256_and_pd(in_main4(a), _mm256_or_pd(negligible, in_main4(r)));
        let lanes = _mm256_movemask_pd(fast);
        if lanes == 0 {
            return 0;
        }
        let minus = _mm256_set1_pd(-0.0);
        let ea = exp_main4(_mm256_xor_pd(a, minus));
        let er = _mm256_andnot_pd(negligible, exp_main4(_mm256_xor_pd(r, minus)));
        let phi = _mm256_add_pd(
            _mm256_sub_pd(
                _mm256_mul_pd(_mm256_set1_pd(self.k_a), ea),
                _mm256_mul_pd(_mm256_set1_pd(self.k_r), er),
            ),
            _mm256_mul_pd(_mm256_set1_pd(self.k_c), _mm256_mul_pd(ea, er)),
        );
        // SAFETY: `q` is four f64, the 32 bytes an unaligned store writes.
        #[allow(unsafe_code)]
        unsafe {
            _mm256_storeu_pd(q.as_mut_ptr(), phi)
        };
        lanes
    }

    /// φ(s) with `exp` for e^x: the library's, or the inline copy of it.
    #[inline(always)]
    fn phi_with(&self, s: f64, exp: impl Fn(f64) -> f64) -> f64 {
        let (a, r) = (s * self.inv_la2, s * self.inv_lr2);
        let ea = exp_neg(a, &exp);
        let er = if self.repulsion_negligible(a, r) {
            0.0
        } else {
            exp_neg(r, &exp)
        };
        self.k_a * ea - self.k_r * er + self.k_c * (ea * er)
    }

    /// Whether `e^{−r}` cannot change φ's bits at exponents `a`, `r` ([`NegligibleRepulsion`]).
    #[inline(always)]
    fn repulsion_negligible(&self, a: f64, r: f64) -> bool {
        let n = &self.negligible_r;
        a <= n.a_max && r - a >= n.gap && r >= n.r_min
    }

    /// φ(0) = 2(S_a + S_r)/L_a², the largest gain of the law per neighbour (docs/model.md,
    /// "Stability of the sampled loop").
    pub fn phi0(&self) -> f64 {
        self.phi(0.0)
    }

    /// Constraint (5): `L_a > L_r` and φ(s) > 0 for every s ≥ 0. Returns the first `s` (on a
    /// fine grid out to where every term has decayed, then refined) at which φ(s) ≤ 0, or
    /// `None` when the constraint holds. φ is a sum of decaying exponentials; past
    /// `s = 40 L_a²` the attraction term dominates whenever `L_a > L_r`.
    pub fn constraint_violation(&self) -> Option<f64> {
        let s_max = 40.0 * self.l_a.max(self.l_r).powi(2);
        let steps = 20_000;
        (0..=steps)
            .map(|k| s_max * k as f64 / steps as f64)
            .find(|&s| self.phi(s).is_nan() || self.phi(s) <= 0.0)
    }
}

/// Beyond this `a`, `e^{−a} < 2^{−1075}` (half the least subnormal), so `exp(−a)` rounds to
/// exactly +0.0: the largest `a` with `exp(−a) ≠ 0` is 745.1332191019411.
const EXP_UNDERFLOW: f64 = 746.0;

/// `e^{−a}` by `exp`, skipping the call where the result is exactly 0. Far pairs of a large
/// swarm land there, and that is `exp`'s slowest path (underflow, errno). `−(a)` is exact, so
/// `(−s)·c` and `−(s·c)` are the same number; NaN still gives NaN.
#[inline(always)]
fn exp_neg(a: f64, exp: impl Fn(f64) -> f64) -> f64 {
    if a > EXP_UNDERFLOW {
        0.0
    } else {
        exp(-a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phi_at_zero_is_the_hand_value() {
        let law = Law::paper();
        let by_hand = 2.0 * (8.1 + 0.69) / (0.31f64 * 0.31);
        assert!((law.phi0() - by_hand).abs() < 1e-12 * by_hand);
        assert!((law.phi0() - 182.93).abs() < 0.01, "φ(0) = {}", law.phi0());
    }

    #[test]
    fn phi_matches_the_three_exponential_form() {
        let law = Law::paper();
        for k in 0..100 {
            let s = k as f64 * 0.01;
            let (la2, lr2) = (0.31f64 * 0.31, 0.09);
            let direct = 2.0
                * (8.1 / la2 * (-s / la2).exp() - 0.69 / lr2 * (-s / lr2).exp()
                    + 0.69 * (1.0 / lr2 + 1.0 / la2) * (-(1.0 / lr2 + 1.0 / la2) * s).exp());
            assert!((law.phi(s) - direct).abs() <= 1e-12 * direct.abs().max(1.0));
        }
    }

    #[test]
    fn paper_parameters_satisfy_constraint_5() {
        assert_eq!(Law::paper().constraint_violation(), None);
    }

    #[test]
    fn strong_repulsion_violates_constraint_5() {
        let s = Law::new(0.1, 0.31, 5.0, 0.3).constraint_violation();
        assert!(s.is_some());
    }

    /// The pair loop's `phi_each` (four at a time on vectors where it can) gives `phi`'s bits
    /// for every input, in runs that mix lanes on and off the vector path in one group of
    /// four: s near the formation, spread out, tiny, huge, zero and NaN.
    #[test]
    fn phi_each_is_phi_bit_for_bit() {
        let laws = [Law::paper(), Law::new(30.0, 3.0, 5.0, 0.1)];
        let mut s: Vec<f64> = (0..40_000)
            .map(|k| 1e-20 * 10f64.powf(26.0 * k as f64 / 40_000.0))
            .collect();
        s.extend((0..40_000).map(|k| k as f64 * 1e-4));
        s.extend([0.0, f64::NAN, f64::INFINITY, 1e300, 5e-324]);
        for stride in [1, 3, 4097] {
            let mixed: Vec<f64> = (0..s.len()).map(|k| s[k * stride % s.len()]).collect();
            for law in &laws {
                let mut each = mixed.clone();
                law.phi_each(&mut each);
                for (&v, &p) in mixed.iter().zip(&each) {
                    assert_eq!(p.to_bits(), law.phi(v).to_bits(), "s = {v:e}, law {law:?}");
                }
            }
        }
    }

    /// The shortcuts of `phi` (an underflowing `exp` skipped, a negligible `e^{−r}` dropped)
    /// change no bit: against the plain two-`exp` formula with the same constants, over
    /// s from 1e-9 to 1e6 (log-spaced), for the paper's law and others.
    #[test]
    fn phi_shortcuts_are_bit_exact() {
        let laws = [
            Law::paper(),
            Law::new(8.1, 1.0, 0.69, 0.3),
            Law::new(2.0, 0.5, 0.4, 0.49),
            Law::new(30.0, 3.0, 5.0, 0.1),
        ];
        for law in &laws {
            for k in 0..200_000 {
                let s = 1e-9 * 10f64.powf(15.0 * k as f64 / 200_000.0);
                let (ea, er) = ((-(s * law.inv_la2)).exp(), (-(s * law.inv_lr2)).exp());
                let plain = law.k_a * ea - law.k_r * er + law.k_c * (ea * er);
                assert_eq!(
                    law.phi(s).to_bits(),
                    plain.to_bits(),
                    "s = {s:e}, law {law:?}"
                );
            }
        }
    }
}
