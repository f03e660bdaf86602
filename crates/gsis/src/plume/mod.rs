//! Plume figures: per-slice mask, diameter and centre, and each laser beam's path length and column density (DATASET.md section 6).
