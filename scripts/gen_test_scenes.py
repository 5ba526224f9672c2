import json, math, sys

def room(X, Y, H, alb):
    q = lambda o,u,v: {"type":"quad","origin":o,"edge_u":u,"edge_v":v}
    return [
      ("floor",   q([0,0,0],[X,0,0],[0,Y,0]), alb["floor"]),
      ("ceiling", q([0,0,H],[0,Y,0],[X,0,0]), alb["ceiling"]),
      ("wall_west", q([0,0,0],[0,Y,0],[0,0,H]), alb["west"]),
      ("wall_east", q([X,0,0],[0,0,H],[0,Y,0]), alb["east"]),
      ("wall_south", q([0,0,0],[0,0,H],[X,0,0]), alb["south"]),
      ("wall_north", q([0,Y,0],[X,0,0],[0,0,H]), alb["north"]),
    ]

def ring(cx, cy, rx, ry, n, z_eye, tgt_scale, z_tgt, phase=0.0):
    ks = []
    for i in range(n+1):
        a = phase + 2*math.pi*i/n
        ex, ey = cx + rx*math.cos(a), cy + ry*math.sin(a)
        tx, ty = cx - tgt_scale*rx*math.cos(a), cy - tgt_scale*ry*math.sin(a)
        ks.append({"eye":[round(ex,4),round(ey,4),z_eye[i%len(z_eye)]],
                   "target":[round(tx,4),round(ty,4),z_tgt[i%len(z_tgt)]]})
    return ks

def scene(name, X, Y, H, alb, extra, traj, spp=28, seed=7, west_hole=None, size=(64, 48)):
    objs = []
    i = 1
    walls = room(X, Y, H, alb)
    if west_hole:
        # The west wall with an opening (y0..y1, z0..z1) that the window fills, flush.
        (y0, y1, z0, z1) = west_hole
        q = lambda o,u,v: {"type":"quad","origin":o,"edge_u":u,"edge_v":v}
        a = alb["west"]
        walls = [w for w in walls if w[0] != "wall_west"] + [
            ("wall_west_below", q([0,0,0],[0,Y,0],[0,0,z0]), a),
            ("wall_west_above", q([0,0,z1],[0,Y,0],[0,0,H-z1]), a),
            ("wall_west_left", q([0,0,z0],[0,y0,0],[0,0,z1-z0]), a),
            ("wall_west_right", q([0,y1,z0],[0,Y-y1,0],[0,0,z1-z0]), a)]
    for nm, sh, a in walls:
        objs.append({"id":i,"name":nm,"shape":sh,"albedo":a}); i += 1
    for o in extra:
        o = dict(o); o["id"] = i; i += 1; objs.append(o)
    return {"version":1,"name":name,
            "camera":{"width":size[0],"height":size[1],"fov_x_deg":80.0},
            "objects":objs,
            "trajectory":{"up":[0,0,1],"frames":20,"keyframes":traj},
            "render":{"spp":spp,"max_depth":64,"fps":30,"precision":"half","seed":seed},
            "max_edge_m":0.25}

# studio: 5 x 4 x 3, two ceiling lamps of different colours, no window
X,Y,H = 5.0,4.0,3.0
studio = scene("studio", X,Y,H,
  {"floor":[0.4,0.42,0.45],"ceiling":[0.75,0.75,0.72],"west":[0.55,0.5,0.3],
   "east":[0.25,0.4,0.55],"south":[0.65,0.55,0.5],"north":[0.35,0.55,0.35]},
  [
   {"name":"lamp_warm","shape":{"type":"quad","origin":[1.25,1.5,H-0.02],"edge_u":[0,0.75,0],"edge_v":[0.75,0,0]},
    "emission":[14.0,10.0,6.0]},
   {"name":"lamp_cool","shape":{"type":"quad","origin":[3.25,2.0,H-0.02],"edge_u":[0,0.75,0],"edge_v":[0.75,0,0]},
    "emission":[10.0,13.0,18.0]},
   {"name":"diffuse_ball","shape":{"type":"sphere","center":[1.3,2.9,0.4],"radius":0.4,"subdivisions":4},
    "albedo":[0.6,0.55,0.2]},
   {"name":"glossy_ball","shape":{"type":"sphere","center":[2.5,1.6,0.45],"radius":0.45,"subdivisions":4},
    "albedo":[0.15,0.35,0.12],"roughness":0.3,"specular":0.6},
   {"name":"satin_ball","shape":{"type":"sphere","center":[3.6,2.5,0.45],"radius":0.45,"subdivisions":4},
    "albedo":[0.45,0.12,0.3],"roughness":0.6,"specular":1.0},
  ],
  ring(2.5, 2.0, 1.7, 1.3, 8, [1.5,1.3,1.6,1.8], 0.9, [0.4,0.9,0.5,2.3]))

# loft: 7 x 3 x 2.8, window on the short west wall, small bright lamp. 128 x 96: at 64 x 48 a
# pixel spans 1.25 degrees and the sharp lobe (roughness 0.15) is seen in too few pixels to be
# identified (fit 0.05 +- 0.19, the jackknife sigma saying so); at 128 x 96, 0.13 +- 0.05.
X,Y,H = 7.0,3.0,2.8
loft = scene("loft", X,Y,H,
  {"floor":[0.15,0.15,0.15],"ceiling":[0.85,0.85,0.85],"west":[0.6,0.6,0.55],
   "east":[0.3,0.5,0.25],"south":[0.7,0.45,0.3],"north":[0.35,0.4,0.6]},
  [
   {"name":"window","shape":{"type":"quad","origin":[0.0,0.5,0.7],"edge_u":[0,2.0,0],"edge_v":[0,0,1.4]},
    "emission":[5.0,5.5,6.5]},
   {"name":"lamp","shape":{"type":"quad","origin":[4.75,1.25,H-0.02],"edge_u":[0,0.5,0],"edge_v":[0.5,0,0]},
    "emission":[30.0,26.0,21.0]},
   {"name":"glossy_ball","shape":{"type":"sphere","center":[2.6,1.5,0.45],"radius":0.45,"subdivisions":4},
    "albedo":[0.5,0.4,0.1],"roughness":0.15,"specular":0.8},
   {"name":"crate","shape":{"type":"box","min":[5.2,0.4,0.0],"max":[6.0,1.2,0.7]},
    "albedo":[0.2,0.45,0.5]},
  ],
  [{"eye":e,"target":t} for e,t in [
    ([1.0,1.5,1.6],[6.5,1.5,0.3]), ([2.0,0.4,1.4],[4.0,2.8,0.4]), ([3.5,0.4,1.8],[3.5,2.8,2.4]),
    ([5.0,0.5,1.5],[6.8,2.5,0.2]), ([6.3,1.5,1.6],[0.5,1.5,0.3]), ([3.5,1.5,1.5],[0.0,1.5,1.5]), ([5.0,2.6,1.4],[3.0,0.3,0.4]),
    ([3.5,2.6,1.8],[3.5,0.2,2.4]), ([1.6,0.4,1.5],[0.0,2.6,1.6]), ([1.5,1.5,1.5],[6.5,1.5,2.6])]], west_hole=(0.5,2.5,0.7,2.1), size=(128, 96))

for s in (studio, loft):
    json.dump(s, open(f"{sys.argv[1]}/{s['name']}.json","w"), indent=1)
    open(f"{sys.argv[1]}/{s['name']}.json","a").write("\n")
