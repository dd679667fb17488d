"""The modulus uncertainty at one pose (acc. Sec. 3): the modulus box, its vertices and the worst-case
objective (acc. Eq. 25, `uncertainty.box`), and the robust compensation over the box
(`uncertainty.robust`, beyond the paper)."""
