//! A matrix view of f32 values, as the host kernels and the portable product take them.

/// A matrix view of f32 values: its `[rows, columns]` and their strides, from `values[0]`.
#[derive(Clone, Copy)]
pub(super) struct Mat<'a> {
    pub(super) values: &'a [f32],
    pub(super) shape: [usize; 2],
    pub(super) strides: [isize; 2],
}

impl<'a> Mat<'a> {
    /// `values` as a row-major `[rows, columns]` matrix.
    pub fn new(values: &'a [f32], rows: usize, columns: usize) -> Self {
        assert!(
            values.len() >= rows * columns,
            "{} values for [{rows}, {columns}]",
            values.len()
        );
        Self {
            values,
            shape: [rows, columns],
            strides: [columns as isize, 1],
        }
    }

    /// Rows `..top` and `top..`.
    pub(super) fn split_rows(self, top: usize) -> (Self, Self) {
        let [rows, columns] = self.shape;
        let bottom = Self {
            values: &self.values[top * self.strides[0] as usize..],
            shape: [rows - top, columns],
            strides: self.strides,
        };
        (
            Self {
                shape: [top, columns],
                ..self
            },
            bottom,
        )
    }

    pub fn t(self) -> Self {
        Self {
            values: self.values,
            shape: [self.shape[1], self.shape[0]],
            strides: [self.strides[1], self.strides[0]],
        }
    }
}
