//! Where a setting sits on the cost/error plane: the Pareto front, its knee (by the chord
//! rule and by diminishing returns), and where the default setting sits on each panel.

use super::rows::{by_sequence, mean_rows, overall, SweepRow, COSTS, ERRORS};

/// Indices of the points on the Pareto front (no other point has lower or equal cost and
/// lower or equal error, one of them strictly), by ascending cost.
pub fn pareto_front(points: &[(f64, f64)]) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..points.len())
        .filter(|&i| points[i].0.is_finite() && points[i].1.is_finite())
        .collect();
    idx.sort_by(|&a, &b| {
        points[a]
            .0
            .total_cmp(&points[b].0)
            .then(points[a].1.total_cmp(&points[b].1))
    });
    let mut front = Vec::new();
    let mut best = f64::INFINITY;
    for i in idx {
        if points[i].1 < best {
            best = points[i].1;
            front.push(i);
        }
    }
    front
}

/// The knee of a front (indices into `points`, by ascending cost): the front point farthest
/// from the chord joining its ends, in log cost and error normalised to the front's range.
pub fn knee(points: &[(f64, f64)], front: &[usize]) -> Option<usize> {
    if front.len() < 3 {
        return front.first().copied();
    }
    let (a, b) = (points[front[0]], points[*front.last()?]);
    let lx = |x: f64| x.max(1e-12).ln();
    let (x0, x1) = (lx(a.0), lx(b.0));
    let (y0, y1) = (b.1, a.1);
    let nx = |x: f64| (lx(x) - x0) / (x1 - x0).max(1e-12);
    let ny = |y: f64| (y - y0) / (y1 - y0).max(1e-12);
    // Chord from (0, 1) to (1, 0): distance of (x, y) below it is (1 - x - y) / sqrt 2.
    front.iter().copied().max_by(|&i, &j| {
        let d = |k: usize| 1.0 - nx(points[k].0) - ny(points[k].1);
        d(i).total_cmp(&d(j))
    })
}

/// The knee of diminishing returns of a front (indices into `points`, by ascending cost):
/// the cheapest front point from which no dearer front point lowers the error by more than
/// `gain` (relative) per doubling of the cost, i.e. `e_p / e_q - 1 < gain log2(c_q / c_p)`
/// for every dearer `q`. Unlike the chord rule it does not depend on how far the sweep
/// reaches below the knee (a collapsed cheapest setting moves the chord, not this).
pub fn returns_knee(points: &[(f64, f64)], front: &[usize], gain: f64) -> Option<usize> {
    front.iter().enumerate().find_map(|(i, &p)| {
        let (cp, ep) = points[p];
        front[i + 1..]
            .iter()
            .all(|&q| {
                let (cq, eq) = points[q];
                eq <= 0.0 || ep / eq - 1.0 < gain * (cq / cp).log2()
            })
            .then_some(p)
    })
}

/// The gain per doubling of cost below which [`default_position`] calls a front flat
/// ([`returns_knee`]): 5 %.
pub const RETURNS_GAIN: f64 = 0.05;

/// Where the default sits on each panel's front: `(panel, on_front, chord knee, returns
/// knee)` ([`knee`], [`returns_knee`] at [`RETURNS_GAIN`]).
pub fn default_position(rows: &[SweepRow]) -> Vec<(String, bool, String, String)> {
    let mut out = Vec::new();
    let mut all = mean_rows(rows);
    all.extend(overall(rows));
    for seq_rows in by_sequence(&all) {
        for (cost_name, cost) in COSTS {
            for (err_name, err) in ERRORS {
                if !seq_rows.iter().any(|r| err(r).is_finite()) {
                    continue;
                }
                let pts: Vec<(f64, f64)> = seq_rows.iter().map(|r| (cost(r), err(r))).collect();
                let front = pareto_front(&pts);
                let on = front.iter().any(|&i| seq_rows[i].setting == "default");
                let name = |k: Option<usize>| k.map_or("-".to_string(), |i| seq_rows[i].setting.clone());
                let k = name(knee(&pts, &front));
                let r = name(returns_knee(&pts, &front, RETURNS_GAIN));
                out.push((format!("{}: {err_name} vs {cost_name}", seq_rows[0].sequence), on, k, r));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pareto_front_and_knee() {
        // (cost, error): 3 dominates 4, the front is 0, 1, 2, 5 by cost.
        let p = [
            (1.0, 0.9),
            (2.0, 0.3),
            (4.0, 0.2),
            (3.0, 0.35),
            (5.0, 0.25),
            (8.0, 0.18),
        ];
        assert_eq!(pareto_front(&p), vec![0, 1, 2, 5]);
        assert_eq!(knee(&p, &pareto_front(&p)), Some(1));
        // Returns: from 1 (2.0, 0.3), doubling to 2 buys 50 % (> 5 %): not flat; from 2
        // (4.0, 0.2), 8.0 buys 11 % for one doubling: flat at 20 %, not at 5 %.
        let f = pareto_front(&p);
        assert_eq!(returns_knee(&p, &f, 0.2), Some(2));
        assert_eq!(returns_knee(&p, &f, 0.05), Some(5));
        assert_eq!(returns_knee(&p, &f, 1.0), Some(1), "0.3 / 0.2 - 1 = 0.5 < 1");
        // A collapsed cheapest point moves the chord knee, not the returns knee.
        let mut q = p.to_vec();
        q[0] = (0.1, 50.0);
        let g = pareto_front(&q);
        assert_eq!(returns_knee(&q, &g, 0.2), Some(2));
    }
}
