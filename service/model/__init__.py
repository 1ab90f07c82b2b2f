"""The NAHACO network (Eq. 11-22), its features, CARL training (Eq. 23) and export."""
