//! Slices stacked to a volume and the files people open: VTK ImageData, iso-surfaces, pictures (Sect. 2.7 of the paper).
