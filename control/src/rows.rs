//! Matrix-vector products for the small, mostly-zero matrices a step multiplies by: the
//! matrix row-major, or its non-zeros, rows grouped by how many they have, when few enough
//! entries are non-zero (the matrices of filter cascades and joined loops are mostly exact
//! zeros). Either form sums a row's products in column order, so the choice changes no
//! value.

use nalgebra::DMatrix;

/// `m`'s entries row by row.
pub(crate) fn row_major(m: &DMatrix<f64>) -> Vec<f64> {
    let mut out = Vec::with_capacity(m.nrows() * m.ncols());
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            out.push(m[(i, j)]);
        }
    }
    out
}

/// Row widths with a fixed-width dense sum.
const FIXED_WIDTHS: usize = 16;

/// A matrix prepared for products with vectors.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Rows {
    /// Every entry, row-major, `cols` to a row.
    Dense { values: Vec<f64>, cols: usize },
    /// The non-zeros, (column, value) pairs in column order, grouped by how many a row has.
    Sparse(Box<Sparse>),
}

/// The non-zeros of a matrix's rows: rows of one to four non-zeros in fixed-size groups
/// (their sums unroll), longer rows as ranges of `entries`, rows without any apart.
#[derive(Debug, Clone, PartialEq, Default)]
pub(crate) struct Sparse {
    empty: Vec<u32>,
    one: Vec<(u32, [(u32, f64); 1])>,
    two: Vec<(u32, [(u32, f64); 2])>,
    three: Vec<(u32, [(u32, f64); 3])>,
    four: Vec<(u32, [(u32, f64); 4])>,
    /// (row, first entry, end of its entries).
    long: Vec<(u32, u32, u32)>,
    entries: Vec<(u32, f64)>,
}

impl Rows {
    /// `m` in the faster form: dense when its rows have at most 16 entries (a fixed-width sum
    /// costs less than walking even one non-zero per row), otherwise sparse when at most a
    /// third of it is non-zero, or half from 64 entries on.
    pub(crate) fn of(m: &DMatrix<f64>) -> Self {
        Self::of_row_major(&row_major(m), m.ncols())
    }

    /// As [`Rows::of`] for a row-major `m` with `cols` columns.
    pub(crate) fn of_row_major(m: &[f64], cols: usize) -> Self {
        let nonzero = m.iter().filter(|v| **v != 0.0).count();
        let sparse = 3 * nonzero <= m.len() || (m.len() >= 64 && 2 * nonzero <= m.len());
        if cols > FIXED_WIDTHS && sparse {
            Self::sparse(m, cols)
        } else {
            Rows::Dense {
                values: m.to_vec(),
                cols,
            }
        }
    }

    /// The non-zeros of the row-major `m` with `cols` columns, whatever their number.
    pub(crate) fn sparse(m: &[f64], cols: usize) -> Self {
        fn group<const K: usize>(row: u32, nonzeros: &[(u32, f64)]) -> (u32, [(u32, f64); K]) {
            (row, std::array::from_fn(|k| nonzeros[k]))
        }
        let mut sparse = Sparse::default();
        for (i, row) in m.chunks(cols.max(1)).enumerate() {
            let i = i as u32;
            let nonzeros: Vec<(u32, f64)> = row
                .iter()
                .enumerate()
                .filter(|(_, v)| **v != 0.0)
                .map(|(j, v)| (j as u32, *v))
                .collect();
            match nonzeros.len() {
                0 => sparse.empty.push(i),
                1 => sparse.one.push(group(i, &nonzeros)),
                2 => sparse.two.push(group(i, &nonzeros)),
                3 => sparse.three.push(group(i, &nonzeros)),
                4 => sparse.four.push(group(i, &nonzeros)),
                _ => {
                    let start = sparse.entries.len() as u32;
                    sparse.entries.extend_from_slice(&nonzeros);
                    sparse.long.push((i, start, sparse.entries.len() as u32));
                }
            }
        }
        Rows::Sparse(Box::new(sparse))
    }

    /// out = M·v (one output per row).
    pub(crate) fn product(&self, v: &[f64], out: &mut [f64]) {
        self.apply::<false>(v, out);
    }

    /// out += M·v, each row's product summed first and then added.
    pub(crate) fn add_product(&self, v: &[f64], out: &mut [f64]) {
        self.apply::<true>(v, out);
    }

    fn apply<const ADD: bool>(&self, v: &[f64], out: &mut [f64]) {
        match self {
            Rows::Dense { values, cols } => match *cols {
                1 => dense::<1, ADD>(values, v, out),
                2 => dense::<2, ADD>(values, v, out),
                3 => dense::<3, ADD>(values, v, out),
                4 => dense::<4, ADD>(values, v, out),
                5 => dense::<5, ADD>(values, v, out),
                6 => dense::<6, ADD>(values, v, out),
                7 => dense::<7, ADD>(values, v, out),
                8 => dense::<8, ADD>(values, v, out),
                9 => dense::<9, ADD>(values, v, out),
                10 => dense::<10, ADD>(values, v, out),
                11 => dense::<11, ADD>(values, v, out),
                12 => dense::<12, ADD>(values, v, out),
                13 => dense::<13, ADD>(values, v, out),
                14 => dense::<14, ADD>(values, v, out),
                15 => dense::<15, ADD>(values, v, out),
                16 => dense::<16, ADD>(values, v, out),
                k => {
                    for (i, o) in out.iter_mut().enumerate() {
                        // Rows by offset, not chunks_exact: that divides on every call.
                        let row = &values[i * k..(i + 1) * k];
                        let dot: f64 = row.iter().zip(v).map(|(a, b)| a * b).sum();
                        *o = if ADD { *o + dot } else { dot };
                    }
                }
            },
            Rows::Sparse(m) => {
                // A row without non-zeros is the empty sum, −0.0 (which adds nothing).
                if !ADD {
                    for &i in &m.empty {
                        out[i as usize] = -0.0;
                    }
                }
                short::<1, ADD>(&m.one, v, out);
                short::<2, ADD>(&m.two, v, out);
                short::<3, ADD>(&m.three, v, out);
                short::<4, ADD>(&m.four, v, out);
                for &(i, a, b) in &m.long {
                    let entries = &m.entries[a as usize..b as usize];
                    let dot: f64 = entries.iter().map(|(c, x)| x * v[*c as usize]).sum();
                    let o = &mut out[i as usize];
                    *o = if ADD { *o + dot } else { dot };
                }
            }
        }
    }
}

/// The sparse product for rows of `K` non-zeros (the same sum, term for term, as an
/// iterator's: from −0.0, in column order).
fn short<const K: usize, const ADD: bool>(
    rows: &[(u32, [(u32, f64); K])],
    v: &[f64],
    out: &mut [f64],
) {
    for (i, entries) in rows {
        let mut dot = -0.0;
        for (c, x) in entries {
            dot += x * v[*c as usize];
        }
        let o = &mut out[*i as usize];
        *o = if ADD { *o + dot } else { dot };
    }
}

/// The dense product for rows of `K` entries, `K` fixed at compile time so that each row's
/// sum unrolls (the same sum, term for term, as for any width).
fn dense<const K: usize, const ADD: bool>(values: &[f64], v: &[f64], out: &mut [f64]) {
    let (rows, _) = values.as_chunks::<K>();
    let v = &v[..K];
    for (o, row) in out.iter_mut().zip(rows) {
        let dot: f64 = row.iter().zip(v).map(|(a, b)| a * b).sum();
        *o = if ADD { *o + dot } else { dot };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// out += M·v if `add`, else out = M·v.
    fn apply(m: &Rows, v: &[f64], add: bool, out: &mut [f64]) {
        if add {
            m.add_product(v, out);
        } else {
            m.product(v, out);
        }
    }

    #[test]
    fn both_forms_give_the_same_products_bit_for_bit() {
        let m = DMatrix::from_row_slice(
            4,
            5,
            &[
                0.3, 0.0, 0.0, -1.7, 0.0, //
                0.0, 0.0, 0.0, 0.0, 0.0, //
                1e-3, 2.5, 0.0, 0.0, 7.0, //
                0.0, 0.0, -0.4, 0.0, 0.0,
            ],
        );
        let dense = Rows::Dense {
            values: row_major(&m),
            cols: 5,
        };
        let sparse = Rows::sparse(&row_major(&m), 5);
        assert!(
            matches!(Rows::of(&m), Rows::Dense { cols: 5, .. }),
            "rows of 5 stay dense"
        );
        let wide = DMatrix::from_fn(3, 20, |i, j| if j == 4 * i { 1.0 } else { 0.0 });
        assert!(
            matches!(Rows::of(&wide), Rows::Sparse(_)),
            "3 of 60 non-zero"
        );
        let twelve = DMatrix::from_fn(3, 12, |i, j| if j == 4 * i { 1.0 } else { 0.0 });
        assert!(
            matches!(Rows::of(&twelve), Rows::Dense { cols: 12, .. }),
            "rows of 12 have a fixed-width sum"
        );
        let v = [0.1, -2.0, 3.3, 1e5, -0.7];
        for add in [false, true] {
            let (mut a, mut b) = ([1.0, 2.0, 3.0, 4.0], [1.0, 2.0, 3.0, 4.0]);
            apply(&dense, &v, add, &mut a);
            apply(&sparse, &v, add, &mut b);
            let want: Vec<f64> = (0..4)
                .map(|i| {
                    let dot: f64 = (0..5).map(|j| m[(i, j)] * v[j]).sum();
                    if add {
                        [1.0, 2.0, 3.0, 4.0][i] + dot
                    } else {
                        dot
                    }
                })
                .collect();
            for i in 0..4 {
                assert_eq!(a[i], want[i], "dense row {i}");
                assert_eq!(b[i], want[i], "sparse row {i}");
            }
        }
    }

    #[test]
    fn every_width_sums_like_the_plain_loop_bit_for_bit() {
        // Widths with a fixed-width path (1-8) and without (9, 11).
        for cols in (1..=9).chain([11]) {
            let rows = 3;
            let entry = |i: usize, j: usize| {
                ((i * 31 + j * 17) as f64 * 0.37).sin() * 10f64.powi(j as i32 % 5 - 2)
            };
            let values: Vec<f64> = (0..rows * cols)
                .map(|k| entry(k / cols, k % cols))
                .collect();
            let v: Vec<f64> = (0..cols).map(|j| (j as f64 * 1.3).cos() * 1e3).collect();
            let m = Rows::Dense {
                values: values.clone(),
                cols,
            };
            let (mut set, mut added) = (vec![0.0; rows], vec![0.5; rows]);
            m.product(&v, &mut set);
            m.add_product(&v, &mut added);
            for i in 0..rows {
                let dot: f64 = (0..cols).map(|j| values[i * cols + j] * v[j]).sum();
                assert_eq!(set[i].to_bits(), dot.to_bits(), "width {cols}, row {i}");
                assert_eq!(
                    added[i].to_bits(),
                    (0.5 + dot).to_bits(),
                    "width {cols}, row {i}"
                );
            }
        }
    }

    #[test]
    fn sparse_rows_of_every_length_sum_like_the_dense_row_bit_for_bit() {
        // Row i has i non-zeros (0 to 7: the empty, fixed-size and long groups), some of
        // them negative, against a vector with zeros of both signs.
        let cols = 9;
        let m: Vec<f64> = (0..8 * cols)
            .map(|k| {
                let (i, j) = (k / cols, k % cols);
                if (j + i) % cols < i {
                    ((k * 7919) % 13) as f64 * 0.37 - 2.0
                } else {
                    0.0
                }
            })
            .collect();
        let sparse = Rows::sparse(&m, cols);
        let dense = Rows::Dense {
            values: m.clone(),
            cols,
        };
        for v in [
            vec![0.3, -1.1, 2.5e3, -0.0, 7.0, 0.0, -3.3e-4, 1.0, -9.0],
            vec![0.0; 9],
            vec![-0.0; 9],
        ] {
            for add in [false, true] {
                let (mut a, mut b) = (vec![0.5; 8], vec![0.5; 8]);
                apply(&sparse, &v, add, &mut a);
                apply(&dense, &v, add, &mut b);
                for i in 0..8 {
                    let dot: f64 = (0..cols)
                        .filter(|j| m[i * cols + j] != 0.0)
                        .map(|j| m[i * cols + j] * v[j])
                        .sum();
                    let want = if add { 0.5 + dot } else { dot };
                    assert_eq!(a[i].to_bits(), want.to_bits(), "sparse row {i}, {v:?}");
                    if dot != 0.0 {
                        assert_eq!(b[i].to_bits(), want.to_bits(), "dense row {i}, {v:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn a_mostly_filled_matrix_stays_dense() {
        let m = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 0.0, 4.0]);
        assert!(matches!(Rows::of(&m), Rows::Dense { cols: 2, .. }));
    }
}
