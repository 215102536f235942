# A small yard: grass, a gravel ring, and a mud patch inside it that no demonstration drives
# over. 24 x 16 cells of 0.5 m (12 m east x 8 m north). Walked through in examples/README.md.
name: yard
resolution: 0.5          # metres per cell
origin: [0.0, 0.0]       # x, y (metres) of the lower-left corner of cell (row 0, col 0)
connectivity: 8
terrains: [grass, gravel, mud]
features:                # one grey PNG per terrain: white = this terrain (feature 1.0)
  grass: grass.png
  gravel: gravel.png
  mud: mud.png
passable: passable.png   # white = passable, black = obstacle (a shed, a tree, a wall)
demonstrations:          # each one ends at its goal: the goal is its LAST cell
  - drive_east_north.csv # row,col cells
  - drive_south_east.csv # row,col cells
  - drive_west.csv       # x,y poses in metres (the yaw column is ignored)
tests:                   # start and goal as [row, col]
  - {name: across, start: [9, 19], goal: [9, 0]}      # the straight line crosses the mud
  - {name: corner, start: [2, 0], goal: [15, 19]}
dangerous: mud           # the terrain whose risk (fraction of a path on it) is reported
