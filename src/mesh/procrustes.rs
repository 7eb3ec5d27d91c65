//! Similarity / rigid Procrustes alignment.
