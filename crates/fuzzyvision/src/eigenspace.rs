//! PCA eigenspace over energy-normalised image vectors (Murase & Nayar).
