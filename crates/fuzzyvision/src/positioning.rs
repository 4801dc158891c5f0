//! Calibration-free fine-positioning: training pose planner, preprocessing, angle encoding, servo loop.
