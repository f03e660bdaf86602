//! Tomographic reconstruction of one cross-section per Z from few views (Sect. 2.6 of the paper).
