//! The Rerun bridge. Filled by the viewer-bridge issue.
