//! Small dense kernels of the stepper on plain slices, in nalgebra's own operation order.
//!
//! Contract: every function here returns, bit for bit, what the nalgebra call named in its
//! doc returns for dynamically sized operands (nalgebra 0.33: `dot` sums eight interleaved
//! accumulators from 8 elements up, `gemv` accumulates column by column as
//! y ← (α·a_ij)·x_j + y). The engine's spike times are decided by comparisons of these
//! numbers, so a kernel that rounded differently could move a spike; these only drop
//! nalgebra's shape checks, views and per-column dispatch, which at D ≈ 8 cost more than the
//! arithmetic.

/// `a.dot(b)` of two dynamic vectors (equal lengths).
#[inline]
pub(super) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len();
    let b = &b[..n];
    if n < 8 {
        // No accumulator holds a product: nalgebra's sum is +0 plus the products in order.
        return a.iter().zip(b).fold(0.0, |s, (x, y)| s + x * y);
    }
    let mut res = 0.0;
    let mut i = 0;
    let mut acc = [0.0f64; 8];
    while n - i >= 8 {
        for k in 0..8 {
            acc[k] += a[i + k] * b[i + k];
        }
        i += 8;
    }
    res += acc[0] + acc[4];
    res += acc[1] + acc[5];
    res += acc[2] + acc[6];
    res += acc[3] + acc[7];
    for k in i..n {
        res += a[k] * b[k];
    }
    res
}

/// `v.norm()`.
#[inline]
pub(super) fn norm(v: &[f64]) -> f64 {
    dot(v, v).sqrt()
}

/// `v.amax()` (the largest |v_i|, 0 for an empty vector).
#[inline]
pub(super) fn amax(v: &[f64]) -> f64 {
    // Four running maxima, not one chain: max is exact, so any grouping gives the same
    // number, and a NaN is skipped either way (`>` is false for it, as `f64::max` ignores it).
    let mut m = [0.0f64; 4];
    let mut chunks = v.chunks_exact(4);
    for c in &mut chunks {
        for k in 0..4 {
            let a = c[k].abs();
            m[k] = if a > m[k] { a } else { m[k] };
        }
    }
    for &x in chunks.remainder() {
        let a = x.abs();
        m[0] = if a > m[0] { a } else { m[0] };
    }
    let (a, b) = (m[0].max(m[1]), m[2].max(m[3]));
    a.max(b)
}

/// `y.gemv(alpha, A, x, beta)` with A column-major, `y.len()` rows and `x.len()` columns.
#[inline]
pub(super) fn gemv(y: &mut [f64], alpha: f64, a: &[f64], x: &[f64], beta: f64) {
    let rows = y.len();
    if x.is_empty() {
        if beta == 0.0 {
            y.iter_mut().for_each(|v| *v = 0.0);
        } else {
            y.iter_mut().for_each(|v| *v *= beta);
        }
        return;
    }
    let col = &a[..rows];
    let xj = x[0];
    if beta == 0.0 {
        for (yi, &aij) in y.iter_mut().zip(col) {
            *yi = alpha * aij * xj;
        }
    } else {
        for (yi, &aij) in y.iter_mut().zip(col) {
            *yi = alpha * aij * xj + beta * *yi;
        }
    }
    for (j, &xj) in x.iter().enumerate().skip(1) {
        let col = &a[j * rows..(j + 1) * rows];
        // β = 1 from the second column on: 1·y = y exactly.
        for (yi, &aij) in y.iter_mut().zip(col) {
            *yi += alpha * aij * xj;
        }
    }
}

/// `y.gemv_tr(1.0, A, x, 0.0)`: y_j = a_jᵀx with A column-major, `x.len()` rows.
#[inline]
pub(super) fn gemv_tr(y: &mut [f64], a: &[f64], x: &[f64]) {
    let rows = x.len();
    for (j, yj) in y.iter_mut().enumerate() {
        // α = 1: 1·(a_jᵀx) is a_jᵀx.
        *yj = dot(&a[j * rows..(j + 1) * rows], x);
    }
}

/// A column-major matrix without its exact zeros, for the latent dynamics' sparse F, Φ, Ψ
/// and readout basis (block structure: most entries are 0). Its products equal the dense
/// kernels' up to the sign of an exact zero result: a skipped term adds ±0, which leaves
/// every nonzero partial sum as it is, and each row's (or accumulator's) remaining terms
/// are added in the same order.
#[derive(Debug, Clone)]
pub(super) struct Sparse {
    rows: usize,
    cols: usize,
    /// (column, row, value) in column-major order: one flat loop keeps each row's terms in
    /// column order, as the dense product adds them.
    entries: Vec<(u32, u32, f64)>,
    /// Entries of column j: start[j]..start[j + 1], those in rows below 8·⌊rows/8⌋ (the
    /// dot product's accumulators) before split[j].
    start: Vec<u32>,
    split: Vec<u32>,
    /// [`Sparse::gemv_tr`] without the accumulator array, when no column has two entries
    /// in one accumulator (fewer than 16 rows, or sparse enough).
    pairs: Option<Pairs>,
}

/// Each column's dot product as nalgebra sums it when every accumulator holds at most one
/// product: the sums acc_k + acc_{k+4} (k = 0..4, empty ones left out) in order, then the
/// tail. A pair with one product is that product (p + 0 = p).
#[derive(Debug, Clone)]
struct Pairs {
    /// (row a, row b or [`SINGLE`], value a, value b), column j's at start[j]..start[j + 1].
    terms: Vec<(u32, u32, f64, f64)>,
    start: Vec<u32>,
}

const SINGLE: u32 = u32::MAX;

impl Pairs {
    fn new(s: &Sparse) -> Option<Self> {
        let (mut terms, mut start) = (Vec::new(), vec![0u32]);
        for j in 0..s.cols {
            let mut acc: [Option<(u32, f64)>; 8] = [None; 8];
            for &(_, i, v) in &s.entries[s.start[j] as usize..s.split[j] as usize] {
                let slot = &mut acc[(i % 8) as usize];
                if slot.is_some() {
                    return None;
                }
                *slot = Some((i, v));
            }
            for k in 0..4 {
                match (acc[k], acc[k + 4]) {
                    (Some((a, va)), Some((b, vb))) => terms.push((a, b, va, vb)),
                    (Some((a, va)), None) | (None, Some((a, va))) => {
                        terms.push((a, SINGLE, va, 0.0))
                    }
                    (None, None) => {}
                }
            }
            for &(_, i, v) in &s.entries[s.split[j] as usize..s.start[j + 1] as usize] {
                terms.push((i, SINGLE, v, 0.0));
            }
            start.push(terms.len() as u32);
        }
        Some(Pairs { terms, start })
    }
}

impl Sparse {
    /// From a column-major `rows × cols` matrix.
    pub(super) fn new(a: &[f64], rows: usize, cols: usize) -> Self {
        let (mut start, mut split) = (vec![0u32], Vec::new());
        let mut entries = Vec::new();
        let main = rows / 8 * 8;
        for j in 0..cols {
            for (i, &v) in a[j * rows..(j + 1) * rows].iter().enumerate() {
                if i == main {
                    split.push(entries.len() as u32);
                }
                if v != 0.0 {
                    entries.push((j as u32, i as u32, v));
                }
            }
            if main == rows {
                split.push(entries.len() as u32);
            }
            start.push(entries.len() as u32);
        }
        let mut s = Sparse {
            rows,
            cols,
            entries,
            start,
            split,
            pairs: None,
        };
        s.pairs = Pairs::new(&s);
        s
    }

    /// [`gemv`] (up to the sign of exact zeros).
    #[inline]
    pub(super) fn gemv(&self, y: &mut [f64], alpha: f64, x: &[f64], beta: f64) {
        debug_assert!(y.len() == self.rows && x.len() == self.cols);
        if beta == 0.0 {
            y.iter_mut().for_each(|v| *v = 0.0);
        } else if beta != 1.0 {
            y.iter_mut().for_each(|v| *v *= beta);
        }
        for &(j, i, v) in &self.entries {
            y[i as usize] += alpha * v * x[j as usize];
        }
    }

    /// [`gemv_tr`] (up to the sign of exact zeros): each column's dot product keeps
    /// nalgebra's eight accumulators and its tail.
    #[inline]
    pub(super) fn gemv_tr(&self, y: &mut [f64], x: &[f64]) {
        debug_assert!(y.len() == self.cols && x.len() == self.rows);
        if let Some(p) = &self.pairs {
            for (j, yj) in y.iter_mut().enumerate() {
                let mut res = 0.0;
                for &(a, b, va, vb) in &p.terms[p.start[j] as usize..p.start[j + 1] as usize] {
                    let pa = va * x[a as usize];
                    res += if b == SINGLE {
                        pa
                    } else {
                        pa + vb * x[b as usize]
                    };
                }
                *yj = res;
            }
            return;
        }
        for (j, yj) in y.iter_mut().enumerate() {
            let (a, m, b) = (
                self.start[j] as usize,
                self.split[j] as usize,
                self.start[j + 1] as usize,
            );
            let mut acc = [0.0f64; 8];
            for &(_, i, v) in &self.entries[a..m] {
                acc[(i % 8) as usize] += v * x[i as usize];
            }
            let mut res = 0.0;
            res += acc[0] + acc[4];
            res += acc[1] + acc[5];
            res += acc[2] + acc[6];
            res += acc[3] + acc[7];
            for &(_, i, v) in &self.entries[m..b] {
                res += v * x[i as usize];
            }
            *yj = res;
        }
    }

    /// Stored entries over all entries.
    pub(super) fn density(&self) -> f64 {
        self.entries.len() as f64 / (self.rows * self.cols).max(1) as f64
    }
}

/// A matrix product in whichever form is cheaper (same numbers either way, see [`Sparse`]).
#[derive(Debug, Clone)]
pub(super) enum Mat {
    Dense(Vec<f64>),
    Sparse(Sparse),
}

impl Mat {
    /// Column-major `rows × cols`; sparse below half full.
    pub(super) fn new(a: &[f64], rows: usize, cols: usize) -> Self {
        let s = Sparse::new(a, rows, cols);
        if s.density() < 0.5 {
            Mat::Sparse(s)
        } else {
            Mat::Dense(a.to_vec())
        }
    }

    #[inline]
    pub(super) fn gemv(&self, y: &mut [f64], alpha: f64, x: &[f64], beta: f64) {
        match self {
            Mat::Dense(a) => gemv(y, alpha, a, x, beta),
            Mat::Sparse(s) => s.gemv(y, alpha, x, beta),
        }
    }

    #[inline]
    pub(super) fn gemv_tr(&self, y: &mut [f64], x: &[f64]) {
        match self {
            Mat::Dense(a) => gemv_tr(y, a, x),
            Mat::Sparse(s) => s.gemv_tr(y, x),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random(rng: &mut ChaCha8Rng, n: usize) -> Vec<f64> {
        (0..n)
            .map(|_| rng.gen_range(-1.0..1.0) * 10f64.powi(rng.gen_range(-3..3)))
            .collect()
    }

    #[test]
    fn kernels_match_nalgebra_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        // gemv_tr's two paths: by pairs, and through the accumulators.
        let mut paths = [false; 2];
        for n in 0..20 {
            for m in [1usize, 2, 3, 7, 8, 9, 17] {
                let a = DMatrix::from_vec(n, m, random(&mut rng, n * m));
                let x = DVector::from_vec(random(&mut rng, m));
                let xt = DVector::from_vec(random(&mut rng, n));
                let y0 = DVector::from_vec(random(&mut rng, n));
                for (alpha, beta) in [(1.0, 0.0), (1.0, 1.0), (0.37, 0.0), (0.37, 1.0), (2.0, 0.5)]
                {
                    let mut want = y0.clone();
                    want.gemv(alpha, &a, &x, beta);
                    let mut got = y0.as_slice().to_vec();
                    gemv(&mut got, alpha, a.as_slice(), x.as_slice(), beta);
                    assert_eq!(want.as_slice(), &got[..], "gemv {n}x{m} {alpha} {beta}");
                }
                let mut want = DVector::zeros(m);
                want.gemv_tr(1.0, &a, &xt, 0.0);
                let mut got = vec![0.0; m];
                gemv_tr(&mut got, a.as_slice(), xt.as_slice());
                assert_eq!(want.as_slice(), &got[..], "gemv_tr {n}x{m}");
            }
            // Sparse forms: equal up to the sign of zeros (compared as numbers).
            for m in [1usize, 3, 8, 11] {
                let mut vals = random(&mut rng, n * m);
                for v in vals.iter_mut() {
                    if rng.gen_bool(0.7) {
                        *v = 0.0;
                    }
                }
                let a = DMatrix::from_vec(n, m, vals);
                let sp = Sparse::new(a.as_slice(), n, m);
                paths[sp.pairs.is_some() as usize] = true;
                let x = DVector::from_vec(random(&mut rng, m));
                let xt = DVector::from_vec(random(&mut rng, n));
                for (alpha, beta) in [(1.0, 0.0), (1.0, 1.0), (0.37, 0.0), (2.0, 0.5)] {
                    let mut want = DVector::from_vec(random(&mut rng, n));
                    let mut got = want.as_slice().to_vec();
                    want.gemv(alpha, &a, &x, beta);
                    sp.gemv(&mut got, alpha, x.as_slice(), beta);
                    assert!(want.iter().zip(&got).all(|(a, b)| a == b), "sparse gemv");
                }
                let mut want = DVector::zeros(m);
                want.gemv_tr(1.0, &a, &xt, 0.0);
                let mut got = vec![0.0; m];
                sp.gemv_tr(&mut got, xt.as_slice());
                assert!(want.iter().zip(&got).all(|(a, b)| a == b), "sparse gemv_tr");
            }
            let v = DVector::from_vec(random(&mut rng, n));
            let w = DVector::from_vec(random(&mut rng, n));
            assert_eq!(
                v.dot(&w).to_bits(),
                dot(v.as_slice(), w.as_slice()).to_bits()
            );
            assert_eq!(v.norm().to_bits(), norm(v.as_slice()).to_bits());
            assert_eq!(v.amax().to_bits(), amax(v.as_slice()).to_bits());
        }
        assert_eq!(paths, [true, true]);
    }
}
