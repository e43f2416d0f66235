//! RGA and Gershgorin bands of the thesis's MIMO plants.

use quell_control::analysis::{gershgorin_bands, log_grid, rga};
use quell_control::tf::TransferFunction;
use quell_control::tfm::TfMatrix;

fn fopdt(k: f64, t: f64, theta: f64) -> Option<TransferFunction> {
    Some(TransferFunction::fopdt(k, t, theta).unwrap())
}

fn two_by_two(g: [[(f64, f64, f64); 2]; 2]) -> TfMatrix {
    TfMatrix::new(
        g.iter()
            .map(|row| row.iter().map(|(k, t, d)| fopdt(*k, *t, *d)).collect())
            .collect(),
    )
    .unwrap()
}

#[test]
fn relative_gains_of_the_thesis_plants() {
    // λ11 = 1/(1 − g12 g21/(g11 g22)).
    let wood_berry = two_by_two([
        [(12.8, 16.7, 1.0), (-18.9, 21.0, 3.0)],
        [(6.6, 10.9, 7.0), (-19.4, 14.4, 3.0)],
    ]);
    let l = rga(&wood_berry.dc_gain()).unwrap();
    assert!(
        (l[(0, 0)] - 1.0 / (1.0 - 18.9 * 6.6 / (12.8 * 19.4))).abs() < 1e-12,
        "{l}"
    );
    assert!((l[(0, 0)] - 2.0094).abs() < 1e-4, "the classic value 2.01");
    assert!((l[(0, 0)] + l[(0, 1)] - 1.0).abs() < 1e-12 && (l[(0, 0)] - l[(1, 1)]).abs() < 1e-12);
    let four_tank = two_by_two([
        [(0.6, 256.0, 60.0), (0.41, 256.0, 120.0)],
        [(0.42, 186.0, 120.0), (0.56, 186.0, 60.0)],
    ]);
    let l = rga(&four_tank.dc_gain()).unwrap();
    assert!((l[(0, 0)] - 1.0 / (1.0 - 0.41 * 0.42 / (0.6 * 0.56))).abs() < 1e-12);
    // §6.3.1 prints Δ = 1 − G12 G21/(G11 G22)|_{s=0} = 0.5882 for the Shell model: λ11 = 1/Δ.
    let shell = two_by_two([
        [(4.05, 27.0, 27.0), (1.77, 60.0, 28.0)],
        [(5.39, 50.0, 18.0), (5.72, 60.0, 14.0)],
    ]);
    let l = rga(&shell.dc_gain()).unwrap();
    assert!(
        (1.0 / l[(0, 0)] - 0.5882).abs() < 5e-5,
        "Δ = {}",
        1.0 / l[(0, 0)]
    );
    assert!(rga(&nalgebra::DMatrix::from_row_slice(
        2,
        2,
        &[1.0, 2.0, 2.0, 4.0]
    ))
    .is_err());
    assert!(rga(&nalgebra::DMatrix::from_row_slice(1, 2, &[1.0, 2.0])).is_err());
}

#[test]
fn gershgorin_bands_show_the_interaction() {
    let wood_berry = two_by_two([
        [(12.8, 16.7, 1.0), (-18.9, 21.0, 3.0)],
        [(6.6, 10.9, 7.0), (-19.4, 14.4, 3.0)],
    ]);
    let grid = log_grid(1e-3, 10.0, 10);
    assert_eq!(grid.len(), 41);
    assert!((grid[0] - 1e-3).abs() < 1e-15 && (grid[40] - 10.0).abs() < 1e-12);
    let bands = gershgorin_bands(|s| wood_berry.eval(s), &grid);
    assert_eq!(bands.len(), 2);
    // At low frequency row 1 is not dominant (18.9 > 12.8), row 2 is (6.6 < 19.4).
    let (r1, r2) = (bands[0][0], bands[1][0]);
    assert!(
        !r1.dominant() && (r1.radius - 18.9).abs() < 0.01 && (r1.center.norm() - 12.8).abs() < 0.01
    );
    assert!(r2.dominant());
    // A diagonal matrix has zero radii everywhere.
    let diagonal = TfMatrix::new(vec![
        vec![fopdt(1.0, 2.0, 0.5), None],
        vec![None, fopdt(3.0, 1.0, 0.0)],
    ])
    .unwrap();
    for band in gershgorin_bands(|s| diagonal.eval(s), &grid) {
        assert!(band.iter().all(|d| d.radius == 0.0 && d.dominant()));
    }
}

#[test]
fn the_direct_method_makes_the_four_tank_diagonally_dominant() {
    // §5.5.1 "Gershgorin band interpretation of decoupling": the bands of G·C (compensated)
    // are far narrower than those of G, up to the closed-loop bandwidth (~1/λ).
    use quell_control::decoupling::direct_2x2;
    let g = two_by_two([
        [(0.6, 256.0, 60.0), (0.41, 256.0, 120.0)],
        [(0.42, 186.0, 120.0), (0.56, 186.0, 60.0)],
    ]);
    let c = direct_2x2(&g, [53.0, 39.0]).unwrap();
    let grid = log_grid(1e-4, 1e-2, 10);
    let open = gershgorin_bands(|s| g.eval(s), &grid);
    let compensated = gershgorin_bands(|s| g.eval(s) * c.eval(s), &grid);
    for row in 0..2 {
        for (o, k) in open[row].iter().zip(&compensated[row]) {
            let (ratio_open, ratio_comp) = (o.radius / o.center.norm(), k.radius / k.center.norm());
            assert!(
                ratio_comp < 0.05 && ratio_comp < 0.1 * ratio_open,
                "row {row}, ω = {}: {ratio_comp} vs {ratio_open}",
                o.omega
            );
            assert!(k.dominant());
        }
    }
}
