//! The Parquet tables of the analysis stages (`analysis::stages`): one [`TableSpec`] each, written
//! through the recorders' writer (`record::parquet::Table`), units and descriptions in the field
//! metadata. `schemas/analysis_tables.json` describes them; `tests/analysis_stages.rs` checks that
//! file against [`TABLES`] ([`schema_document`] renders it).
//!
//! The file names do not collide with the recorder's `frames`, `breaks`, `energies`, `target`
//! and `summary`, so the analysis may write into the run's table folder.

use crate::record::parquet::{ColSpec, ColType, TableSpec};

use ColType::*;

/// Table-level metadata keys (schema metadata) shared by several tables.
pub mod meta {
    /// Σ particle masses of the run \[kg] (fragment tables).
    pub const TOTAL_MASS_KG: &str = "sonofrag.total_mass_kg";
    /// Smallest particle mass of the run \[kg] (fragment tables): with the total it fixes the
    /// first F(m) bin edge of an accumulation over runs.
    pub const PARTICLE_MASS_MIN_KG: &str = "sonofrag.particle_mass_min_kg";
    /// What joins particles into one fragment: `beams` or `beams_and_contacts`.
    pub const GROUPING: &str = "sonofrag.grouping";
    /// JSON array of the n + 1 bin edges of F(m) (normalised mass).
    pub const BIN_EDGES: &str = "sonofrag.bin_edges";
    pub const BINS_PER_DECADE: &str = "sonofrag.bins_per_decade";
    /// `per_realization` or `per_fragment`.
    pub const NORMALISATION: &str = "sonofrag.normalisation";
    /// S in F = N/(S Δm).
    pub const NORMALISER: &str = "sonofrag.normaliser";
    pub const REALIZATIONS: &str = "sonofrag.realizations";
    /// Fragments below the first / above the last edge, not in any bin.
    pub const FRAGMENTS_BELOW: &str = "sonofrag.fragments_below";
    pub const FRAGMENTS_ABOVE: &str = "sonofrag.fragments_above";
    /// JSON of the `AnalysisOptions` the table was written with.
    pub const OPTIONS: &str = "sonofrag.analysis_options";
}

pub const FRAGMENT_HISTORY: TableSpec = TableSpec {
    name: "fragment_history",
    row: "the fragment partition at one frame (model.md §8 Fragments, Moments)",
    columns: &[
        ("step", U64, "1", "step of the frame"),
        ("time_s", F64, "s", "simulated time"),
        ("broken_beams", U64, "1", "beams broken up to this frame"),
        ("fragments", U64, "1", "N_f, connected components of intact beams (isolated particles count)"),
        ("m_max", F64, "1", "largest fragment mass / total mass"),
        ("m_second", F64, "1", "second-largest fragment mass / total mass; NaN with one fragment"),
        ("m1", F64, "1", "M_1 = sum of m_i without the largest (debris mass fraction)"),
        ("m2", F64, "1", "M_2 = sum of m_i^2 without the largest"),
        ("mean_mass", F64, "1", "M_2/M_1, mean fragment mass; NaN when M_1 = 0"),
    ],
};

const FRAGMENT_COLUMNS: &[ColSpec] = &[
    ("fragment", U32, "index", "fragment id (ids of the beam partition are dense and never reused)"),
    ("parent", U32, "index", "fragment it split from; 4294967295 for none"),
    ("particles", U32, "1", "particle count"),
    ("mass_kg", F64, "kg", "sum of particle masses"),
    ("mass_fraction", F64, "1", "mass / total mass"),
    ("size_s", F64, "1", "s = (mass fraction)^(1/3), equal-mass sphere diameter over D (model.md §8 Q3)"),
    ("centroid_x_m", F64, "m", "centre of mass x at the last frame"),
    ("centroid_y_m", F64, "m", "centre of mass y at the last frame"),
    ("centroid_z_m", F64, "m", "centre of mass z at the last frame"),
    ("velocity_x_m_per_s", F64, "m/s", "centre-of-mass velocity x at the last frame"),
    ("velocity_y_m_per_s", F64, "m/s", "centre-of-mass velocity y at the last frame"),
    ("velocity_z_m_per_s", F64, "m/s", "centre-of-mass velocity z at the last frame"),
    ("equivalent_diameter_m", F64, "m", "2 (sum r_p^3)^(1/3): sphere of the fragment's solid volume"),
    ("separation_time_s", F64, "s", "time of the break that created the fragment; NaN if present at the start"),
];

pub const FRAGMENTS: TableSpec = TableSpec {
    name: "fragments",
    row: "one fragment at the end of the run (beam partition)",
    columns: FRAGMENT_COLUMNS,
};

pub const FRAGMENTS_TOUCHING: TableSpec = TableSpec {
    name: "fragments_touching",
    row: "one group of touching fragments at the end of the run (beams or contacts; optional)",
    columns: FRAGMENT_COLUMNS,
};

pub const MASS_DISTRIBUTION: TableSpec = TableSpec {
    name: "mass_distribution",
    row: "one logarithmic bin of the fragment mass density F(m) (model.md §8)",
    columns: &[
        ("bin", U32, "index", "bin index"),
        ("m_lo", F64, "1", "lower edge, normalised mass M/M_tot"),
        ("m_hi", F64, "1", "upper edge"),
        ("m_centre", F64, "1", "geometric centre sqrt(m_lo m_hi)"),
        ("count", F64, "1", "fragments in the bin, summed over realizations"),
        ("density", F64, "1", "F = count/(S (m_hi - m_lo)), per unit normalised mass; S in the metadata"),
        ("sigma", F64, "1", "Poisson error sqrt(count)/(S (m_hi - m_lo))"),
    ],
};

pub const ASTROM_FIT: TableSpec = TableSpec {
    name: "astrom_fit",
    row: "one fit of F(m) = A[(1-b) m^-tau exp(-m/m0) + b exp(-m/m1)] (seed Eq. 1)",
    columns: &[
        ("fit", Utf8, "", "tau_fixed (tau = 5/3) or tau_free"),
        (
            "status",
            Utf8,
            "",
            "ok, or why the fit failed (then every float is NaN and dof, bins_used, iterations are 0)",
        ),
        ("amplitude", F64, "1", "A, in the units of density"),
        (
            "amplitude_sigma",
            F64,
            "1",
            "1 sigma of A (unscaled Poisson covariance); any sigma is NaN for a parameter the data do not constrain at the minimum (docs/decisions.md)",
        ),
        ("beta", F64, "1", "beta in [0, 1]"),
        ("beta_sigma", F64, "1", "1 sigma of beta"),
        ("tau", F64, "1", "tau"),
        ("tau_sigma", F64, "1", "1 sigma of tau; 0 when fixed"),
        ("m0", F64, "1", "power-law cutoff m0 (normalised mass)"),
        ("m0_sigma", F64, "1", "1 sigma of m0"),
        ("m1", F64, "1", "exponential scale m1 (normalised mass)"),
        ("m1_sigma", F64, "1", "1 sigma of m1"),
        ("chi2", F64, "1", "Pearson chi-square over the bins used"),
        ("dof", U64, "1", "bins used - free parameters"),
        ("bins_used", U64, "1", "populated bins inside the fit range, which the fit used (0 if it failed)"),
        ("iterations", U64, "1", "Levenberg-Marquardt iterations of the last pass"),
    ],
};

pub const Q3: TableSpec = TableSpec {
    name: "q3",
    row: "one fragment of the cumulative mass-weighted size distribution, by increasing size",
    columns: &[
        ("size_s", F64, "1", "s = (M/M_tot)^(1/3)"),
        ("q3", F64, "1", "mass fraction of fragments of size <= s"),
        ("q3_mid", F64, "1", "fragments smaller than s plus half of those at s (the fitted point)"),
    ],
};

pub const Q3_WEIBULL_FIT: TableSpec = TableSpec {
    name: "q3_weibull_fit",
    row: "the fit Q3(s) = 1 - exp[-(s/s_c)^k_s] (model.md §8)",
    columns: &[
        ("status", Utf8, "", "ok, or why the fit failed (then every float is NaN and points is 0)"),
        ("s_min", F64, "1", "smallest size fitted"),
        ("s_c", F64, "1", "scale s_c"),
        ("s_c_sigma", F64, "1", "1 sigma of s_c (residual-scaled, indicative)"),
        ("k_s", F64, "1", "shape k_s"),
        ("k_s_sigma", F64, "1", "1 sigma of k_s"),
        ("rms_residual", F64, "1", "rms misfit in Q3"),
        ("points", U64, "1", "points fitted"),
    ],
};

pub const AZIMUTHAL_CORRELATION: TableSpec = TableSpec {
    name: "azimuthal_correlation",
    row: "one separation bin of g(theta) of broken-beam midpoints in one time window (model.md §8)",
    columns: &[
        ("scope", Utf8, "", "window (breaks in [t_start, t_end)) or cumulative (breaks before t_end)"),
        ("window", U32, "index", "time window index k: [k w, (k+1) w)"),
        ("t_start_s", F64, "s", "window start"),
        ("t_end_s", F64, "s", "window end"),
        ("theta_lo_rad", F64, "rad", "lower edge of the azimuth separation bin"),
        ("theta_hi_rad", F64, "rad", "upper edge"),
        ("points", U64, "1", "broken-beam midpoints used (outside the axis cut)"),
        ("pairs", U64, "1", "pairs in this bin"),
        ("g", F64, "1", "g = pairs/(P dtheta/pi); uniform azimuths give 1; NaN with no pair"),
    ],
};

pub const POLAR_ORIENTATION: TableSpec = TableSpec {
    name: "polar_orientation",
    row: "one |cos theta| bin of broken-beam axes against the impact axis z in one time window",
    columns: &[
        ("scope", Utf8, "", "window or cumulative, as in azimuthal_correlation"),
        ("window", U32, "index", "time window index"),
        ("t_start_s", F64, "s", "window start"),
        ("t_end_s", F64, "s", "window end"),
        ("cos_lo", F64, "1", "lower edge in |cos theta|"),
        ("cos_hi", F64, "1", "upper edge in |cos theta|"),
        ("theta_lo_rad", F64, "rad", "arccos(cos_hi)"),
        ("theta_hi_rad", F64, "rad", "arccos(cos_lo)"),
        ("beams", U64, "1", "broken beams in the bin (axes in the initial configuration)"),
        ("density", F64, "1", "density of |cos theta|; isotropic axes give 1; NaN with no beam"),
        ("ratio_to_initial", F64, "1", "density / density of all initial beams (packing anisotropy removed)"),
    ],
};

pub const DAMAGE_MAP: TableSpec = TableSpec {
    name: "damage_map",
    row: "one axisymmetric (r, h) bin of broken / initial beams, initial configuration (model.md §8)",
    columns: &[
        ("r_bin", U32, "1", "radial bin index, 0 at the impact axis (the same region in every realization)"),
        ("h_bin", U32, "1", "height bin index, 0 at the specimen's lowest point"),
        ("r_lo_m", F64, "m", "lower distance from the impact axis"),
        ("r_hi_m", F64, "m", "upper distance"),
        ("h_lo_m", F64, "m", "lower height above the plate"),
        ("h_hi_m", F64, "m", "upper height"),
        ("initial_beams", U64, "1", "beams whose initial midpoint lies in the bin"),
        ("broken_beams", U64, "1", "of those, broken at the end"),
        ("damage", F64, "1", "broken/initial; NaN where the bin holds no beam"),
    ],
};

pub const DAMAGE_FRONT: TableSpec = TableSpec {
    name: "damage_front",
    row: "the newest failures at one time: breaks in (t - w, t]",
    columns: &[
        ("time_s", F64, "s", "evaluation time t"),
        ("failures", U64, "1", "breaks in the window"),
        ("max_height_m", F64, "m", "highest break midpoint above the plate at the time of the break; NaN if none"),
        ("mean_height_m", F64, "m", "mean height above the plate; NaN if none"),
    ],
};

pub const ENERGY_BALANCE: TableSpec = TableSpec {
    name: "energy_balance",
    row: "the energy balance at one sample (model.md §8 Energetics)",
    columns: &[
        ("step", U64, "1", "step"),
        ("time_s", F64, "s", "simulated time"),
        ("kinetic_j", F64, "J", "translational + rotational kinetic energy"),
        ("elastic_j", F64, "J", "beam + sphere-contact + plate-contact elastic energy"),
        ("contact_damping_dissipated_j", F64, "J", "dissipated by contact damping"),
        ("plate_damping_dissipated_j", F64, "J", "dissipated by plate damping"),
        ("friction_dissipated_j", F64, "J", "dissipated by friction"),
        ("background_damping_dissipated_j", F64, "J", "dissipated by background damping"),
        ("breakage_dissipated_j", F64, "J", "released by broken beams"),
        ("beam_damping_dissipated_j", F64, "J", "dissipated by beam damping"),
        ("dissipated_j", F64, "J", "sum of the six dissipation channels"),
        ("plate_work_j", F64, "J", "net work done by the plate on the sample"),
        ("plate_work_in_j", F64, "J", "sum of positive plate-work increments between samples (pumped in)"),
        ("plate_work_out_j", F64, "J", "minus the sum of negative increments (taken out by the plate)"),
        ("external_work_j", F64, "J", "work of constant external loads"),
        ("balance_j", F64, "J", "kinetic + elastic + dissipated - plate work - external work"),
        ("balance_drift_j", F64, "J", "balance_j minus its value at the first sample"),
    ],
};

pub const ENERGY_PARTITION: TableSpec = TableSpec {
    name: "energy_partition",
    row: "one source or sink of energy over the run (where the energy went)",
    columns: &[
        (
            "component",
            Utf8,
            "",
            "initial_mechanical, plate_work, external_work (sources); final_kinetic, final_elastic, the dissipation channels, unaccounted (sinks; unaccounted = sources - the other sinks = -balance_drift_j of energy_balance, so the sinks add up to the sources)",
        ),
        ("side", Utf8, "", "source or sink"),
        ("energy_j", F64, "J", "energy"),
        ("fraction_of_input", F64, "1", "energy / (initial mechanical + plate work + external work)"),
    ],
};

pub const ANALYSIS_SUMMARY: TableSpec = TableSpec {
    name: "analysis_summary",
    row: "one run: the end values of every analysis stage (NaN where a stage was not run or failed)",
    columns: &[
        ("scene_name", Utf8, "", "scene name"),
        ("final_time_s", F64, "s", "simulated time at the end"),
        ("broken_beams", U64, "1", "beams broken during the run"),
        ("last_break_time_s", F64, "s", "time the last beam broke; NaN if none broke"),
        ("fragments", F64, "1", "N_f at the end"),
        ("m_max", F64, "1", "largest fragment mass / total mass"),
        ("m_second", F64, "1", "second-largest / total mass"),
        ("mean_mass", F64, "1", "M_2/M_1"),
        ("fragments_touching", F64, "1", "groups of touching fragments; NaN when the option is off"),
        ("mass_conservation_error", F64, "1", "(sum of fragment masses - total mass) / total mass"),
        ("astrom_fixed_beta", F64, "1", "beta with tau = 5/3"),
        ("astrom_fixed_beta_sigma", F64, "1", "1 sigma"),
        ("astrom_fixed_m0", F64, "1", "m0 with tau = 5/3"),
        ("astrom_fixed_m1", F64, "1", "m1 with tau = 5/3"),
        ("astrom_fixed_chi2_per_dof", F64, "1", "chi2/dof"),
        ("astrom_free_tau", F64, "1", "tau of the free fit"),
        ("astrom_free_tau_sigma", F64, "1", "1 sigma"),
        ("astrom_free_beta", F64, "1", "beta of the free fit"),
        ("weibull_s_c", F64, "1", "Q3 Weibull scale"),
        ("weibull_k_s", F64, "1", "Q3 Weibull shape"),
        ("tension_failures", U64, "1", "breaks whose larger term is the strain term, strain > 0"),
        ("compression_failures", U64, "1", "breaks whose larger term is the strain term, strain <= 0"),
        ("bending_failures", U64, "1", "breaks whose larger term is the bending term"),
        (
            "contact_zone_failures",
            U64,
            "1",
            "breaks whose initial midpoint lies within contact_zone_height_m of the plate",
        ),
        ("contact_zone_height_m", F64, "m", "height of the contact zone (option fraction x specimen diameter)"),
        (
            "azimuthal_peak_rad",
            F64,
            "rad",
            "first peak of g(theta) over all breaks beyond the option's minimum angle; NaN if none",
        ),
        ("initial_mechanical_j", F64, "J", "kinetic + elastic at the first sample"),
        ("plate_work_in_j", F64, "J", "energy the plate pumped in (positive increments)"),
        ("plate_work_j", F64, "J", "net plate work"),
        ("dissipated_j", F64, "J", "all dissipation at the end"),
        ("breakage_dissipated_j", F64, "J", "energy released by broken beams"),
        ("dissipated_per_broken_beam_j", F64, "J", "dissipated_j / broken beams"),
        ("breakage_per_broken_beam_j", F64, "J", "breakage_dissipated_j / broken beams"),
        ("surface_beams", U64, "1", "broken beams whose ends lie in different final fragments"),
        ("new_surface_m2", F64, "m^2", "surface_beams x 2 faces x pi d_b^2/4 (beam section of the scene)"),
        ("dissipated_per_new_surface_j_per_m2", F64, "J/m^2", "dissipated_j / new_surface_m2"),
        ("balance_drift_j", F64, "J", "energy balance at the end minus at the start"),
        (
            "final_mechanical_j",
            F64,
            "J",
            "kinetic + elastic at the last sample (after the contact: what the specimen keeps)",
        ),
        (
            "energy_ratio",
            F64,
            "1",
            "final_mechanical_j / initial_mechanical_j: above 1 the plate pumped energy in (the seed's Fig. 2a)",
        ),
        (
            "broken_beam_fraction",
            F64,
            "1",
            "broken_beams / beams intact at the start (Topology, t = 0); NaN without beams",
        ),
        (
            "single_particle_mass_fraction",
            F64,
            "1",
            "mass in fragments of exactly one particle at the end (beam partition) / total mass",
        ),
        (
            "band_height_m",
            F64,
            "m",
            "thickness h of the 4 height bands: initial height (lowest sphere bottom to highest sphere top, first frame) / 4; band k spans [(k-1) h, k h) above the lowest bottom, band 1 next to the plate",
        ),
        ("broken_beam_fraction_band1", F64, "1", BAND_FRACTION),
        ("broken_beam_fraction_band2", F64, "1", BAND_FRACTION),
        ("broken_beam_fraction_band3", F64, "1", BAND_FRACTION),
        ("broken_beam_fraction_band4", F64, "1", BAND_FRACTION),
        ("break_share_band1", F64, "1", BAND_SHARE),
        ("break_share_band2", F64, "1", BAND_SHARE),
        ("break_share_band3", F64, "1", BAND_SHARE),
        ("break_share_band4", F64, "1", BAND_SHARE),
    ],
};

/// Description of the `broken_beam_fraction_band{k}` columns.
const BAND_FRACTION: &str = "of the beams whose initial midpoint lies in height band k (the column suffix; band 1 next to the plate, see band_height_m), the fraction broken at the end; NaN if the band holds no beam";
/// Description of the `break_share_band{k}` columns.
const BAND_SHARE: &str = "broken beams whose initial midpoint lies in height band k (the column suffix) / all broken beams; NaN if none broke";

/// Every analysis table.
pub const TABLES: [&TableSpec; 14] = [
    &FRAGMENT_HISTORY,
    &FRAGMENTS,
    &FRAGMENTS_TOUCHING,
    &MASS_DISTRIBUTION,
    &ASTROM_FIT,
    &Q3,
    &Q3_WEIBULL_FIT,
    &AZIMUTHAL_CORRELATION,
    &POLAR_ORIENTATION,
    &DAMAGE_MAP,
    &DAMAGE_FRONT,
    &ENERGY_BALANCE,
    &ENERGY_PARTITION,
    &ANALYSIS_SUMMARY,
];

/// The JSON document of `schemas/analysis_tables.json`, rendered from [`TABLES`] in the layout of
/// `schemas/tables.json`.
pub fn schema_document() -> serde_json::Value {
    use serde_json::json;
    let mut tables = serde_json::Map::new();
    for spec in TABLES {
        let columns: Vec<serde_json::Value> = spec
            .columns
            .iter()
            .map(|&(name, ty, unit, description)| {
                let nullable = ty == OptUtf8;
                json!({"name": name, "type": ty.schema_name(), "nullable": nullable, "unit": unit, "description": description})
            })
            .collect();
        tables.insert(
            spec.name.to_string(),
            json!({"file": format!("{}.parquet", spec.name), "row": spec.row, "columns": columns}),
        );
    }
    json!({
        "$comment": "Parquet tables of the analysis stages of one run (src/analysis/tables.rs, written by src/analysis/stages; tests/analysis_stages.rs checks this file against the code). Same conventions as schemas/tables.json: zstd; each field's Arrow metadata carries 'unit' and 'description'; schema metadata sonofrag.table, sonofrag.row, sonofrag.format_version = 1, plus the table-level keys of analysis::tables::meta (bin edges, normalisation, total and smallest particle mass, grouping, analysis options as JSON). Unit '1' = dimensionless, 'index' = an index, '' = text. NaN marks an undefined value (no second fragment, a failed fit).",
        "format_version": 1,
        "tables": tables,
    })
}
