//! Projective invariants: a conic with two or three lines, and a pair of coplanar conics.
