//! What one profile arrives as: a buffer of a [`BufferLayout`] (PROFILE or
//! PARTIAL_PROFILE transmission, one profile per frame) or a row of a
//! [`ContainerLayout`] (container transmission, many profiles per frame).

use crate::codec::{DecodeError, PointMm, decode_into};
use crate::container::ContainerLayout;
use crate::layout::{BufferLayout, Reflection, SensorModel};
use crate::trailer::Trailer;

/// How the sensor transmits its profiles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Transmission {
    /// One profile per frame.
    Profile(BufferLayout),
    /// Rows of rearranged fields, many per frame.
    Container(ContainerLayout),
}

impl Transmission {
    /// The sensor model (scaling of the raw words).
    pub fn model(&self) -> SensorModel {
        match self {
            Transmission::Profile(l) => l.model(),
            Transmission::Container(c) => c.model(),
        }
    }

    /// Points per profile the sensor measures.
    pub fn points(&self) -> u16 {
        match self {
            Transmission::Profile(l) => l.points(),
            Transmission::Container(c) => c.points(),
        }
    }

    /// Bytes of one profile: the buffer, or the row.
    pub fn profile_bytes(&self) -> usize {
        match self {
            Transmission::Profile(l) => l.buffer_len(),
            Transmission::Container(c) => c.row_bytes(),
        }
    }

    /// Decodes one profile's bytes (see [`decode_into`] and
    /// [`ContainerLayout::decode_row_into`]).
    pub fn decode_into(
        &self,
        reflection: Reflection,
        bytes: &[u8],
        points: &mut Vec<Option<PointMm>>,
    ) -> Result<Trailer, DecodeError> {
        match self {
            Transmission::Profile(l) => decode_into(l, reflection, bytes, points),
            Transmission::Container(c) => c.decode_row_into(reflection, bytes, points),
        }
    }
}
