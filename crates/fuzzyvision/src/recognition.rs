//! Fuzzy Invariant Indexing: configurations, acquisition from views, model base, indexing, verification.
