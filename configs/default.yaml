# depal default pipeline: the seed paper's method (surface-graph grouping of shrink-wrapped
# product tops, plane fitting for boxed surfaces). Every threshold is metric, so this one file is
# meant to work across sensors and camera distances; `depal plugins` documents every param.
description: >-
  Seed method: watershed over fused luminance/curvature edges, area + circle classification,
  surface-graph grouping of product tops, RANSAC plane pose.
seed: 0

segmenter:
  plugin: watershed_edges
  params:
    alpha: 0.25                  # eq. 1 weight of luminance vs curvature
    min_region_area_m2: 0.00015  # smaller regions are dropped
    ramp_average_m: 0.04         # beyond the paper: on consumer RGB-D, ramped edges are also sought on the
    ramp_plateau_m: 0.01         # depth averaged 4 cm along them, leading from one level to another
    hole_span_m: 0.02            # beyond the paper: a dropout hole between depths farther apart than
    hole_max_span_steps: 0.5     # 2 cm + half a (noise-scaled) depth step is a boundary, not a speckle
                                 # to bridge (RGB-D box edges over the floor)
    dark_bridge_window_m: 0.05   # beyond the paper: over dark pixels, dropouts are bridged in a 5 cm window
                                 # (a black carton returns depth only in blobs)
    crease_depth_m: 0.002        # the curvature that counts as a certain crease, when the sensor's own noise
                                 # is lower (a noise-free sensor sees shrink film lying 1-5 mm above a top)

classifier:
  plugin: area_circle
  params:
    box_min_area_m2: 0.016       # larger surfaces are boxed items, smaller ones product tops
    circle_min_radius_m: 0.008
    circle_max_radius_m: 0.07
    seam_min_span: 0.8           # beyond the paper: split a box top into equal parts at seams
                                 # (luminance steps or dropouts) crossing it side to side
                                 # (identical cartons pressed together)
    seam_repeat_min_ncc: 0.5     # ... or, with no seam, where its print repeats with that period
    seam_min_side_m: 0.15        # each carton of such a split is at least 15 cm long
    seam_max_part_difference: 0.2 # ... and its parts' mean intensities differ by at most 20% of the brightest
                                 # (a carton printed light on one half and dark on the other is not cut)
    seam_flap_check: true        # ... but a lone seam along the middle of the longer side is one carton's
                                 # flap seam: cut there only when each half shows its own at its middle
    product_seam_split: true     # ... and a pack's carton products segmented as one region likewise
    product_seam_split_rect: true # ... also a region that passes as one rectangular product (two merged)
    box_product_split: true      # ... and a box-sized region, when a product top of its parts' size continues their
                                 # lattice beside it (a pack's carton products segmented together next to their mates)
    box_product_lattice: true    # ... and a box region cut into "cartons" whose seams go on at product scale inside
                                 # them (a layer of carton products pressed together) becomes those product tops
    intensity_circles: true      # beyond the paper: tops the sensor barely saw (black caps) as circles
                                 # in the intensity image over noise and unassigned pixels
    intensity_edge_band: true    # ... also a disc brighter than the thin band just outside it (a can lid
                                 # in its dark rim recess, packed among lids as bright as itself)
    intensity_absorb_fragments: true # ... and a circle takes in the pieces of a top that depth noise broke up
    intensity_refine_centres: true # ... and such a top is centred on its rim's centre refined in the image, not
                                 # on the Hough centre, which moves with the search window's grid
    touching_discs: true         # beyond the paper: a box-sized region made of equal touching circles
                                 # (roll tops joined where they touch) is split into those product tops
    circle_min_region_share: 0.7 # beyond the paper: a filled rectangle whose circle holds under 70% of it is a
                                 # carton product's oblong top, kept whole (not cut to a circle at one end)
    product_slope_noise_k: 2.0   # beyond the paper: a small region tilted past 20 deg whose heights spread less than 2 x the
                                 # sensor's noise (the carton faces' scatter about their planes) is level: a lid under 1-2 cm
                                 # of consumer-stereo noise looks tilted by tens of degrees
    drop_tops_below_tops: true   # beyond the paper: a "top" whose circle encloses a top 2 cm higher (a bottle's
                                 # shoulder ring around its cap) is a lower part of that product: noise
    support_span_spares_tops: true # beyond the paper: within the pallet height of the ground, a round top standing
                                 # out, overlooked by nothing and off every level of pieces is no support (lids on
                                 # a deck seen without the floor, 0.7 m away)

routes:
  box:
    kind: box
    grouper: {plugin: single}
    pose:
      plugin: plane_ransac
      params:
        bridge_dropouts: true    # beyond the paper: dropouts between a face's inliers count for its
                                 # border trimming (dark, speckled carton tops keep their size)
        max_covered_fraction: 0.1 # beyond the paper: a face more than 10% under surfaces 5 cm above it
                                 # is not offered (an item rests on it, or it reaches over a taller one)
  product_top:
    kind: shrink_wrap
    grouper:
      plugin: surface_graph
      params:
        link_distance_m: 0.15    # tops closer than this are linked
        tolerance_rel: 0.05      # cut edges more than 5% (at least 4 mm) off the median spacing
        neighbour_rule: lattice  # beyond the paper: drop shortcut (diagonal) edges, nearest-neighbour
                                 # rule per direction, so rectangular products keep both sides
        median_by_direction: true # ... and each direction is cut around its own median spacing
        min_pack_products: 3     # fewer linked tops are film or a broken pack, not a pickable pack
        lattice_prior: true      # beyond the paper: split a pack whose lattice is a whole multiple
                                 # of the lattice other packs of its spacing show (packs pressed together)
        lattice_min_support: 2   # ... shown by two packs at least (one pack seen in part is no pack size)
        lattice_min_side: 2      # ... and at least two products wide (a single row cuts no pack into rows)
        lattice_outnumbered: true # ... also where other packs show its lattice, if a lattice that tiles it
                                 # is shown by more packs (two 3 x 2 packs pressed together twice)
        lattice_outnumbered_drop_m: 0.0015 # ... and the film along the joints lies 1.5 mm below the lines beside
        lattice_partial: true    # ... and a lattice with empty sites (tops under an item standing on it) cut
                                 # into blocks of a lattice other packs show, where the film confirms the joints
        lattice_film_veto: true  # ... but not where the film seen along the proposed joints lies no lower than
                                 # the lines beside them (one pack's taut film is highest over its middle)
        fragment_max_rel: 0.35   # beyond the paper: tops closer than 0.35 x the spacing are pieces of one top
        min_area_rel: 0.35       # beyond the paper: a top under 0.35 x the area of each of its 3 nearest tops lies
                                 # between products (film in the gap between four cans): dropped
        row_gap_split: true      # beyond the paper: cut between lattice rows whose crossing edges are all
                                 # longer (a gap of a few mm between packs, inside the 5% / 4 mm tolerance)
        row_gap_z: 3.0           # ... by 3 standard errors of the pack's own edge noise (plugin default 4)
        row_gap_min_px: 2.0      # ... and at least 2 pixels wide at the pack's depth (coarse pixels: 640x512)
        row_gap_pooled_noise: true # ... with each pack's edge noise at least that of the packs linked with it pooled
                                 # (three edges of a small pack can agree by chance under a noisy sensor's jitter)
        bridge_split: true       # ... and at a lone edge between two parts, shifted or lengthened (packs misaligned)
        centres_on_plane: true   # beyond the paper: on a noisy sensor (tops scattering > 3 mm about their
                                 # plane) each top centre takes the plane's depth along its ray
        drop_interlopers: true   # beyond the paper: a top the median cut leaves alone (film between the
                                 # products) is set aside and the layer linked again without it
        layer_tilt_se_k: 3.0     # beyond the paper: a layer plane tilted against its tops' mean normal by more
                                 # than 4 deg and 3 standard errors of it runs across two heights: no layer
        layer_normal: scene_up   # beyond the paper: ... judged against the scene's up (the floor's normal) for
                                 # every top, not the tops' own normals, which film and core walls scatter
        film_valley_split: true  # beyond the paper: cut a pack along a lattice line where the film between its
                                 # products lies 3.5 mm (and 3 x the tops' noise) below the lines beside it: the
                                 # films of two packs pressed together wrap down into their joint
        film_cut_lattice_veto: true # ... but not a pack of a lattice two other packs show into parts of lattices
                                 # no other pack shows (a crease in one pack's film halved it)
    pose:
      plugin: plane_ransac
      params:
        max_covered_fraction: 0.1 # ... the same for a pack's rectangle
        pack_lattice_axes: true  # beyond the paper: the rectangle's sides follow the products' rows
                                 # (a pack with a top missing is not turned off them)
        max_pack_side_m: 0.7     # beyond the paper: a "pack" longer than 0.7 m or of more than 48 products
        max_pack_products: 48    # is packs pressed together that came out as one: a failure, not an item
  noise: drop                    # small regions without a circle (film fragments)
  support: drop                  # floor and pallet deck: never offered as items

# engine-wide checks (their defaults, spelled out): a face reaching the image border is only partly
# seen and not offered; a dim intensity image (10/12-bit data in a 16-bit PNG) is lifted before the stages
image_border: {enabled: true, margin_m: 0.005}
# beyond the paper: an item whose face, as the camera sees it, lies 80% inside a face more than 2 cm above
# it would be hidden by that face (bottle shoulders under their caps' pack): not offered
duplicates: {enabled: true, drop_hidden: true}
photometric: {min_bright_level: 0.35, percentile: 99.5}
# the stages see what stands on the ground (the lowest large plane) plus 10 cm of floor, not the whole view
work_area: {enabled: true, min_height_m: 0.03, margin_m: 0.1}
