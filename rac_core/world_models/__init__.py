"""World models P_w shipped with rac-core."""
