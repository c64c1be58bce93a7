"""Commissioning a joint (issue 24): from drives on a bus to identified, designed, verified, stored
and validated parameters (`flexjoint commission`, README "Commissioning")."""
