//! Drawing of overlays (edges, fitted features, detections, labels) onto RGB images.
