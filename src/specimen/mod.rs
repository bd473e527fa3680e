//! Specimen construction (model.md §7), quality report and specimen files.
