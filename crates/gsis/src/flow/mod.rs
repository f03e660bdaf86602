//! Dense displacement between a reference and a flow image: Farneback optical flow and multi-pass correlation (Sect. 2.3 of the paper).
