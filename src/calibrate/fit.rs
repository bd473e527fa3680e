//! Ordinary least-squares straight line, the one fit the calibration needs (slopes of stress
//! against strain, displacement against position, height against arrival time).

/// y ≈ intercept + slope·x, with the coefficient of determination r².
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Line {
    pub slope: f64,
    pub intercept: f64,
    pub r_squared: f64,
    pub points: usize,
}

/// Least-squares line through `(x, y)` points; `None` with fewer than two points or when every x
/// is the same. Sums are taken about the means, in the order given (deterministic).
pub fn line(points: impl IntoIterator<Item = (f64, f64)> + Clone) -> Option<Line> {
    let (mut n, mut sx, mut sy) = (0usize, 0.0, 0.0);
    for (x, y) in points.clone() {
        n += 1;
        sx += x;
        sy += y;
    }
    if n < 2 {
        return None;
    }
    let (mx, my) = (sx / n as f64, sy / n as f64);
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for (x, y) in points {
        let (dx, dy) = (x - mx, y - my);
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
    }
    if sxx.is_nan() || sxx <= 0.0 {
        return None;
    }
    let slope = sxy / sxx;
    let r_squared = if syy > 0.0 { sxy * sxy / (sxx * syy) } else { 1.0 };
    Some(Line { slope, intercept: my - slope * mx, r_squared, points: n })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_line_and_degenerate_input() {
        let pts: Vec<(f64, f64)> = (0..5).map(|i| (i as f64, 2.0 + 3.0 * i as f64)).collect();
        let l = line(pts.iter().copied()).unwrap();
        assert!((l.slope - 3.0).abs() < 1e-12 && (l.intercept - 2.0).abs() < 1e-12);
        assert!((l.r_squared - 1.0).abs() < 1e-12);
        assert!(line([(1.0, 2.0)]).is_none());
        assert!(line([(1.0, 2.0), (1.0, 3.0)]).is_none());
    }
}
