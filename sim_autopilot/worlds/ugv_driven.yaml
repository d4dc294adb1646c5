# The UGV has no scripted motion: it waits on the deck-side for MAVLink commands (a mission's
# ugv_drive / ugv_goto actions, missions/drive_and_land.yaml). Everything else is the default world.
version: 1
ugv:
  motion: null
