//! B-spline basis functions and the tensor-product B-spline fuzzy controller (Zhang & Knoll).
