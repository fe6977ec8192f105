//! The exact flow of ż = F z + b for the stepper: z ← Φ(h) z + Ψ(h) b.
//!
//! Contract: [`Flow::advance`] gives what [`Propagator::advance`] gives for the same network,
//! input and length (the cached Φ, Ψ of the longest step h₀ and, beyond ‖F‖h > 1, the
//! propagator itself, bit for bit; for any other h the same Taylor series through the
//! kernels of [`super::kernels`], to within half an ulp of max|z(h)| plus rounding, tested).
//! The series stops at terms below half an ulp of the result (the propagator's threshold is
//! 1e-17, a tenth of that), and one term earlier when ‖F‖∞ proves that the rest is below
//! it, which spares the product that only confirmed it.
//! [`Flow::advance_from`] takes a velocity w = F z + b the caller has already computed (the
//! series starts with the same product), so a refinement step pays for it once.

use nalgebra::DVector;

use super::kernels::{self, Mat};
use crate::network::latent::{LatentNetwork, Propagator};

#[derive(Debug, Clone)]
pub(super) struct Flow {
    d: usize,
    f: Mat,
    f_norm: f64,
    /// ‖F‖∞ (largest row sum of |F_ij|): bounds each term's growth in the series' norm.
    f_inf: f64,
    /// Bits of h₀ and its Φ, Ψ.
    h0_bits: u64,
    phi0: Mat,
    psi0: Mat,
    w: Vec<f64>,
    tmp: Vec<f64>,
    out: Vec<f64>,
    /// Lengths outside the series' range (never taken by the stepper's own steps).
    fallback: Propagator,
}

impl Flow {
    /// The flow of `net` with Φ(h₀), Ψ(h₀) computed once.
    pub(super) fn new(net: &LatentNetwork, h0: f64) -> Self {
        let d = net.dim();
        let mut fallback = Propagator::new(net);
        fallback.prepare(h0);
        let (phi, psi) = Propagator::phi_psi(net.f(), h0);
        Flow {
            d,
            f: Mat::new(net.f().as_slice(), d, d),
            f_norm: net.f_norm(),
            f_inf: net
                .f()
                .row_iter()
                .map(|r| r.iter().map(|v| v.abs()).sum::<f64>())
                .fold(0.0, f64::max)
                * (1.0 + 1e-12),
            h0_bits: h0.to_bits(),
            phi0: Mat::new(phi.as_slice(), d, d),
            psi0: Mat::new(psi.as_slice(), d, d),
            w: vec![0.0; d],
            tmp: vec![0.0; d],
            out: vec![0.0; d],
            fallback,
        }
    }

    /// Matrix exponentials computed (the one of h₀ and any fallback's).
    pub(super) fn exponentials(&self) -> u64 {
        self.fallback.exponentials
    }

    /// w = F z + b (`DVector::gemv` order: b, then column by column).
    #[inline]
    pub(super) fn velocity(&self, z: &[f64], b: &[f64], w: &mut [f64]) {
        w.copy_from_slice(b);
        self.f.gemv(w, 1.0, z, 1.0);
    }

    /// z ← z(h).
    pub(super) fn advance(&mut self, z: &mut DVector<f64>, b: &DVector<f64>, h: f64) {
        self.advance_with(z, b, h, None);
    }

    /// z ← z(h) given w = F z + b at the current z (as [`Flow::velocity`] computes it).
    pub(super) fn advance_from(
        &mut self,
        z: &mut DVector<f64>,
        b: &DVector<f64>,
        h: f64,
        w: &[f64],
    ) {
        self.advance_with(z, b, h, Some(w));
    }

    fn advance_with(&mut self, z: &mut DVector<f64>, b: &DVector<f64>, h: f64, w: Option<&[f64]>) {
        if h == 0.0 {
            return;
        }
        let zs = z.as_mut_slice();
        if h.to_bits() == self.h0_bits {
            self.phi0.gemv(&mut self.out, 1.0, zs, 0.0);
            self.psi0.gemv(&mut self.out, 1.0, b.as_slice(), 1.0);
            zs.copy_from_slice(&self.out);
            return;
        }
        if self.f_norm * h <= 1.0 {
            self.taylor(zs, b.as_slice(), h, w);
            return;
        }
        self.fallback.advance(z, b, h);
    }

    /// [`Propagator`]'s series: term_k = h^{k+1}/(k+1)! F^k w, summed until a term is below
    /// half an ulp of the result (ε/2 of its largest entry), or until the terms still to come
    /// provably sum to less.
    fn taylor(&mut self, z: &mut [f64], b: &[f64], h: f64, w0: Option<&[f64]>) {
        match w0 {
            Some(w0) => self.w.copy_from_slice(w0),
            None => {
                self.w.copy_from_slice(b);
                self.f.gemv(&mut self.w, 1.0, z, 1.0);
            }
        }
        self.w.iter_mut().for_each(|v| *v *= h);
        for ((o, &zi), &wi) in self.out.iter_mut().zip(z.iter()).zip(&self.w) {
            *o = zi + wi;
        }
        let scale = f64::EPSILON * 0.5 * kernels::amax(&self.out);
        let fh = self.f_inf * h;
        let mut k = 1.0;
        loop {
            if k > 1.0 {
                for (o, &wi) in self.out.iter_mut().zip(&self.w) {
                    *o += wi;
                }
            }
            let size = kernels::amax(&self.w);
            if size <= scale || size == 0.0 || k > 60.0 {
                break;
            }
            // Each later term is at most y = ‖F‖∞h/(k + 1) times the one before (in max
            // norm), so the rest sums to at most size·y/(1 − y).
            let y = fh / (k + 1.0);
            if y < 1.0 && size * y <= scale * (1.0 - y) {
                break;
            }
            k += 1.0;
            self.f.gemv(&mut self.tmp, h / k, &self.w, 0.0);
            std::mem::swap(&mut self.w, &mut self.tmp);
        }
        z.copy_from_slice(&self.out);
        debug_assert_eq!(z.len(), self.d);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::bench::standard_network;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The series' earlier stop changes the result by less than 1e-15 of max|z(h)| against the
    /// propagator, over lengths from 1e-13 s to 1/‖F‖ and states of several scales.
    #[test]
    fn flow_matches_the_propagator_to_1e_15() {
        let base = standard_network(50, 2).unwrap();
        let net = &base.network;
        let d = net.dim();
        let h0 = 2f64.powi((1.0 / net.f_norm()).log2().floor() as i32);
        let mut flow = Flow::new(net, h0);
        let mut prop = Propagator::new(net);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut early = 0;
        for _ in 0..400 {
            let scale = 10f64.powi(rng.gen_range(-3..3));
            let z = DVector::from_fn(d, |_, _| scale * rng.gen_range(-1.0..1.0));
            let b = DVector::from_fn(d, |_, _| scale * rng.gen_range(-1.0..1.0));
            let h = 10f64.powf(rng.gen_range(-13.0..0.0)) / net.f_norm();
            let (mut zf, mut zp) = (z.clone(), z.clone());
            flow.advance(&mut zf, &b, h);
            prop.advance(&mut zp, &b, h);
            let err = (&zf - &zp).amax();
            assert!(err <= 1e-15 * zp.amax(), "h {h}: {err} of {}", zp.amax());
            early += (zf != zp) as usize;
        }
        assert!(early > 0, "the early stop never changed a result");
    }
}
