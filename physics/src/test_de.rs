//! A tiny scene-file deserializer for tests: key/value pairs, as a TOML table gives them.
use serde::de::value::{Error as DeError, MapDeserializer};
use serde::de::{self, Deserialize, IntoDeserializer, Visitor};

/// A scene value: a number or a string.
#[derive(Clone, Copy)]
pub enum V {
    F(f64),
    S(&'static str),
}

impl<'de> IntoDeserializer<'de, DeError> for V {
    type Deserializer = V;
    fn into_deserializer(self) -> V {
        self
    }
}

impl<'de> de::Deserializer<'de> for V {
    type Error = DeError;
    fn deserialize_any<W: Visitor<'de>>(self, v: W) -> Result<W::Value, DeError> {
        match self {
            V::F(x) => v.visit_f64(x),
            V::S(s) => v.visit_borrowed_str(s),
        }
    }
    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string bytes
        byte_buf option unit unit_struct newtype_struct seq tuple tuple_struct map struct
        enum identifier ignored_any
    }
}

/// Deserialize `T` from the pairs.
pub fn parse<T: for<'a> Deserialize<'a>>(pairs: &[(&'static str, V)]) -> Result<T, DeError> {
    T::deserialize(MapDeserializer::new(pairs.iter().copied()))
}
