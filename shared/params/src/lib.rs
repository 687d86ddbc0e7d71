//! layerguard-params: the one Params pattern of layerguard, as in linfa.
//!
//! A parameter type `P` (plain data, deserialised from a config file or built with
//! defaults) has `check(self) -> Result<Valid<P>, E>`; a core takes only a [`Valid<P>`]. So a
//! value that reached a core was checked, once, where it entered. `P::check` is the one
//! place that makes a [`Valid`]: it calls [`Valid::checked`] after it has validated every
//! field.

use std::ops::Deref;

/// Parameters `P` that passed `P::check`.
#[derive(Debug, Clone, PartialEq)]
pub struct Valid<P>(P);

impl<P> Valid<P> {
    /// Wraps `p`: for `P::check` only, once every field of `p` has been validated.
    pub fn checked(p: P) -> Self {
        Self(p)
    }

    /// The parameters.
    pub fn into_inner(self) -> P {
        self.0
    }
}

impl<P> Deref for Valid<P> {
    type Target = P;

    fn deref(&self) -> &P {
        &self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_valid_value_reads_as_its_parameters() {
        let v = Valid::checked((3_u8, "k"));
        assert_eq!((*v).0, 3, "reads through to the tuple");
        assert_eq!(v.clone().into_inner(), (3, "k"));
    }
}
