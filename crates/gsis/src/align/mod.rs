//! Marker alignment of each camera to the common reconstruction axis (Sect. 2.5 of the paper).
