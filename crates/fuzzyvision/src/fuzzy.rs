//! Fuzzy sets, if-then rules and their inference (min over antecedents, max over subrules), with a crisp-interval baseline.
