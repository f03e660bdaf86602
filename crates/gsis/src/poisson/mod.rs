//! Line-integrated density ρ* from the ray displacement by the Poisson equation (3)/(B11) of the paper.
