//! Structured Q1 mesh of the rectangular sample `[0, width] × [0, height]`.
//!
//! Nodes are numbered row by row along x (`id = j * (nx + 1) + i`), which keeps the half
//! bandwidth of the stiffness matrix at `2 (nx + 2) + 1` dofs. Elements are numbered the same
//! way; element nodes are counter-clockwise from the bottom-left one. Gauss point `g` of
//! element `e` has the global id `4 e + g` (this id is also the plugin's `point_id`).

/// The mesh.
#[derive(Clone, Debug)]
pub struct Mesh {
    pub nx: usize,
    pub ny: usize,
    pub width: f64,
    pub height: f64,
    /// Node coordinates (m).
    pub nodes: Vec<[f64; 2]>,
    /// Element connectivity (counter-clockwise).
    pub elems: Vec<[usize; 4]>,
}

impl Mesh {
    /// A uniform `nx × ny` mesh.
    pub fn new(nx: usize, ny: usize, width: f64, height: f64) -> Mesh {
        let mut nodes = Vec::with_capacity((nx + 1) * (ny + 1));
        for j in 0..=ny {
            for i in 0..=nx {
                nodes.push([width * i as f64 / nx as f64, height * j as f64 / ny as f64]);
            }
        }
        let mut elems = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            for i in 0..nx {
                let n0 = j * (nx + 1) + i;
                elems.push([n0, n0 + 1, n0 + nx + 2, n0 + nx + 1]);
            }
        }
        Mesh {
            nx,
            ny,
            width,
            height,
            nodes,
            elems,
        }
    }
    pub fn node(&self, i: usize, j: usize) -> usize {
        j * (self.nx + 1) + i
    }
    pub fn n_nodes(&self) -> usize {
        self.nodes.len()
    }
    pub fn n_dofs(&self) -> usize {
        2 * self.nodes.len()
    }
    pub fn n_gps(&self) -> usize {
        4 * self.elems.len()
    }
    /// Half bandwidth (in dofs) of the assembled matrix.
    pub fn half_bandwidth(&self) -> usize {
        let mut b = 0;
        for e in &self.elems {
            let lo = *e.iter().min().unwrap();
            let hi = *e.iter().max().unwrap();
            b = b.max(2 * (hi - lo) + 1);
        }
        b
    }
    pub fn bottom_nodes(&self) -> Vec<usize> {
        (0..=self.nx).map(|i| self.node(i, 0)).collect()
    }
    pub fn top_nodes(&self) -> Vec<usize> {
        (0..=self.nx).map(|i| self.node(i, self.ny)).collect()
    }
    pub fn left_nodes(&self) -> Vec<usize> {
        (0..=self.ny).map(|j| self.node(0, j)).collect()
    }
    pub fn right_nodes(&self) -> Vec<usize> {
        (0..=self.ny).map(|j| self.node(self.nx, j)).collect()
    }
    /// Element centre (m).
    pub fn centre(&self, e: usize) -> [f64; 2] {
        let mut c = [0.0; 2];
        for &n in &self.elems[e] {
            c[0] += 0.25 * self.nodes[n][0];
            c[1] += 0.25 * self.nodes[n][1];
        }
        c
    }
}
