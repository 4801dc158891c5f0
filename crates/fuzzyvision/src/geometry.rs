//! Homogeneous points, lines, conics and homographies (`x' = Hx`, `l' = H⁻ᵀl`, `C' = H⁻ᵀCH⁻¹`).
