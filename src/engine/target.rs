//! The target plate: absent, static, or vibrating as z(t) = h + a·sin(2πt/w + φ) (model.md §4.3).

/// Motion of the plate surface (its normal is +z; the specimen sits above it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PlateMotion {
    Static { height_m: f64 },
    Vibrating { height_m: f64, amplitude_m: f64, period_s: f64, phase_rad: f64 },
}

impl PlateMotion {
    /// Surface height \[m] at time t \[s].
    #[inline]
    pub fn height(&self, t: f64) -> f64 {
        match *self {
            Self::Static { height_m } => height_m,
            Self::Vibrating { height_m, amplitude_m, period_s, phase_rad } => {
                height_m + amplitude_m * (std::f64::consts::TAU * t / period_s + phase_rad).sin()
            }
        }
    }

    /// Surface velocity \[m/s] at time t \[s].
    #[inline]
    pub fn velocity(&self, t: f64) -> f64 {
        match *self {
            Self::Static { .. } => 0.0,
            Self::Vibrating { amplitude_m, period_s, phase_rad, .. } => {
                let w = std::f64::consts::TAU / period_s;
                amplitude_m * w * (w * t + phase_rad).cos()
            }
        }
    }

    /// Largest surface speed \[m/s], 2πa/w for a vibrating plate.
    pub fn peak_speed(&self) -> f64 {
        match *self {
            Self::Static { .. } => 0.0,
            Self::Vibrating { amplitude_m, period_s, .. } => std::f64::consts::TAU * amplitude_m / period_s,
        }
    }
}
